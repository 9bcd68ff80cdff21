//! `audit --png-dir`: `object-cues.png`, one histogram per cue of the inserted objects against
//! the real ones (range-matched weights, each set normalised to its share of objects), the
//! log-scale cues as log10, with the cue's AUROC in the panel's title.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::compare::range_weights;
use super::objects::cues;
use super::ObjectAudit;
use crate::error::Result;
use crate::io::write_atomic_bytes;
use crate::stats::figures::{draw_err, fonts, with_area, Figure, FONT, SERIES};

const BINS: usize = 24;

/// The histograms of every cue, as one figure.
pub fn object_cues(audit: &ObjectAudit) -> Result<Figure> {
    const NAME: &str = "object-cues";
    fonts()?;
    let cues = cues();
    let weights = range_weights(&audit.objects);
    let mut fig = Figure::blank(NAME, 1500, 900);
    with_area(&mut fig, |root| {
        let e = draw_err(NAME);
        let panels = root.split_evenly((2, 3));
        for ((cue, cmp), area) in cues.iter().zip(&audit.cues).zip(panels.iter()) {
            let values: Vec<(f64, bool, f64)> = (audit.objects.iter().zip(&weights))
                .filter(|(_, w)| **w > 0.0)
                .filter_map(|(o, &w)| {
                    let v = (cue.get)(o)?;
                    let v = cue.log_floor.map_or(v, |f| libm::log10(v.max(f)));
                    Some((v, o.inserted, w))
                })
                .collect();
            let (mut lo, mut hi) = values
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v.0), b.max(v.0))
                });
            if !lo.is_finite() {
                (lo, hi) = (0.0, 1.0);
            }
            if hi - lo < 1e-9 {
                (lo, hi) = (lo - 0.5, hi + 0.5);
            }
            let width = (hi - lo) / BINS as f64;
            let mut hist = [[0.0f64; BINS]; 2];
            let mut total = [0.0f64; 2];
            for (v, inserted, w) in &values {
                let s = usize::from(!*inserted);
                let b = (((v - lo) / width) as usize).min(BINS - 1);
                hist[s][b] += w;
                total[s] += w;
            }
            for s in 0..2 {
                if total[s] > 0.0 {
                    hist[s].iter_mut().for_each(|h| *h /= total[s]);
                }
            }
            let top = hist
                .iter()
                .flatten()
                .fold(0.0f64, |a, &b| a.max(b))
                .max(0.05);
            let title = format!(
                "{}{}  (AUROC {})",
                cue.name,
                if cue.log_floor.is_some() {
                    ", log10"
                } else {
                    ""
                },
                cmp.auroc.map_or("-".into(), |a| format!("{a:.2}"))
            );
            let mut chart = ChartBuilder::on(area)
                .caption(title, (FONT, 18).into_font().style(FontStyle::Bold))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d(lo..hi, 0.0..top * 1.15)
                .map_err(&e)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .y_desc("share of objects")
                .x_label_formatter(&|v| format!("{v:.2}"))
                .y_label_formatter(&|v| format!("{v:.2}"))
                .label_style((FONT, 12))
                .axis_desc_style((FONT, 13))
                .light_line_style(BLACK.mix(0.04))
                .bold_line_style(BLACK.mix(0.12))
                .draw()
                .map_err(&e)?;
            let names = [
                format!("inserted ({})", cmp.objects[0]),
                format!("real ({})", cmp.objects[1]),
            ];
            for s in 0..2 {
                let c = SERIES[s];
                chart
                    .draw_series((0..BINS).map(|b| {
                        let x0 = lo + b as f64 * width;
                        Rectangle::new([(x0, 0.0), (x0 + width, hist[s][b])], c.mix(0.45).filled())
                    }))
                    .map_err(&e)?
                    .label(names[s].clone())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled())
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK.mix(0.3))
                .label_font((FONT, 12))
                .draw()
                .map_err(&e)?;
        }
        Ok(())
    })?;
    Ok(fig)
}

/// Write the figure into `dir`; returns its path.
pub fn write_object_cues(audit: &ObjectAudit, dir: &Path) -> Result<PathBuf> {
    let f = object_cues(audit)?;
    let p = dir.join(f.file_name());
    write_atomic_bytes(&p, &f.png()?)?;
    Ok(p)
}
