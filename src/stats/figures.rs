//! The figures of `lidar-ood stats`, drawn with plotters into RGB buffers and written as PNG
//! (atomically). With two datasets, each figure shows both: side by side for the maps, overlaid
//! in the plots.
//!
//! - `anomaly-density.png`: anomaly points seen from above, sensor at the centre, the
//!   placement circle drawn, log colour scale shared by the panels.
//! - `points-per-object.png`: points of each object against its distance, with the median and
//!   quartiles per 10 m.
//! - `object-distance.png`: how far the objects are.
//! - `range-image.png`: the range image of one scan, remission and labels, objects outlined.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DatasetStats, DENSITY_CELL_M, POINTS_BIN_M};
use crate::dataset::{read_insertions, DatasetJson};
use crate::error::{Error, Result};
use crate::generate::project::Projection;
use crate::io::{read_labeled_scan, write_atomic_bytes, Label, Point};
use crate::manifest::LabelTable;

/// One figure, as RGB8 pixels, row by row.
pub struct Figure {
    pub name: &'static str,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Figure {
    pub(crate) fn blank(name: &'static str, width: u32, height: u32) -> Self {
        Figure {
            name,
            width,
            height,
            rgb: vec![255; (width * height * 3) as usize],
        }
    }

    pub fn file_name(&self) -> String {
        format!("{}.png", self.name)
    }

    pub fn png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| Error::usage(format!("{}: png: {e}", self.name));
        let mut w = enc.write_header().map_err(err)?;
        w.write_image_data(&self.rgb).map_err(err)?;
        w.finish().map_err(err)?;
        Ok(out)
    }
}

/// Series colours: the first dataset blue, the second orange (matplotlib's first two).
pub(crate) const SERIES: [RGBColor; 2] = [RGBColor(31, 119, 180), RGBColor(255, 127, 14)];
pub(crate) const FONT: &str = "sans-serif";

/// DejaVu Sans, embedded, for every text: figures look the same on every machine.
pub(crate) fn fonts() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(Error::usage("the embedded DejaVu Sans font did not load"))
    }
}

pub(crate) fn draw_err<E: std::fmt::Display>(name: &'static str) -> impl Fn(E) -> Error {
    move |e| Error::usage(format!("drawing {name}: {e}"))
}

/// Every figure of one dataset, or of two compared.
pub fn figures(stats: &[DatasetStats]) -> Result<Vec<Figure>> {
    fonts()?;
    Ok(vec![
        density(stats)?,
        points_per_object(stats)?,
        object_distance(stats)?,
        range_image(stats)?,
    ])
}

/// Write every figure into `dir` as PNG; returns the paths.
pub fn write_figures(stats: &[DatasetStats], dir: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for f in figures(stats)? {
        let p = dir.join(f.file_name());
        write_atomic_bytes(&p, &f.png()?)?;
        written.push(p);
    }
    Ok(written)
}

/// The series legend, the same on every plot.
fn legend<'a, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    position: SeriesLabelPosition,
    name: &'static str,
) -> Result<()>
where
    X: Ranged,
    Y: Ranged,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.3))
        .label_font((FONT, 13))
        .draw()
        .map_err(draw_err(name))
}

fn whole(v: &f64) -> String {
    format!("{v:.0}")
}

/// Axes of the two plots: descriptions, whole-number ticks, a faint grid (vertical lines too
/// when `x_grid`).
fn plot_axes<'a, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
    x_grid: bool,
    name: &'static str,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    let mut mesh = chart.configure_mesh();
    if !x_grid {
        mesh.disable_x_mesh();
    }
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&whole)
        .y_label_formatter(&whole)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .light_line_style(BLACK.mix(0.04))
        .bold_line_style(BLACK.mix(0.12))
        .draw()
        .map_err(draw_err(name))
}

pub(crate) fn with_area(
    fig: &mut Figure,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    let name = fig.name;
    let root =
        BitMapBackend::with_buffer(&mut fig.rgb, (fig.width, fig.height)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err(name))?;
    draw(&root)?;
    root.present().map_err(draw_err(name))
}

/// Anomaly points per m² seen from above, on a shared log colour scale.
pub fn density(stats: &[DatasetStats]) -> Result<Figure> {
    const NAME: &str = "anomaly-density";
    let (panel, bar) = (620u32, 120u32);
    let mut fig = Figure::blank(NAME, panel * stats.len() as u32 + bar, panel + 50);
    let max = stats
        .iter()
        .flat_map(|s| s.figures.density.iter().copied())
        .max()
        .unwrap_or(0)
        .max(2) as f64;
    let colour = |n: f64| {
        let [r, g, b] = crate::math::plasma(n.ln() / max.ln());
        RGBColor(r, g, b)
    };
    with_area(&mut fig, |root| {
        let e = draw_err(NAME);
        let body = root
            .titled(
                "Anomaly points seen from above (sensor at the centre)",
                (FONT, 22).into_font().style(FontStyle::Bold),
            )
            .map_err(&e)?;
        let (panels, bar_area) = body.split_horizontally(panel * stats.len() as u32);
        for (s, area) in stats.iter().zip(panels.split_evenly((1, stats.len()))) {
            let r = s.radius_m;
            let mut chart = ChartBuilder::on(&area)
                .caption(
                    format!(
                        "{} ({} points in {} scans)",
                        s.title(),
                        s.anomaly_points,
                        s.scans
                    ),
                    (FONT, 15),
                )
                .margin(12)
                .x_label_area_size(42)
                .y_label_area_size(52)
                .build_cartesian_2d(-r..r, -r..r)
                .map_err(&e)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("x (m), forward")
                .y_desc("y (m), left")
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_label_formatter(&|v| format!("{v:.0}"))
                .label_style((FONT, 13))
                .axis_desc_style((FONT, 14))
                .draw()
                .map_err(&e)?;
            let cells = s.figures.cells;
            let cell = DENSITY_CELL_M;
            chart
                .draw_series(
                    s.figures
                        .density
                        .iter()
                        .enumerate()
                        .filter(|(_, n)| **n > 0)
                        .map(|(i, n)| {
                            let (x0, y0) = (
                                -r + (i % cells) as f64 * cell,
                                -r + (i / cells) as f64 * cell,
                            );
                            Rectangle::new(
                                [(x0, y0), (x0 + cell, y0 + cell)],
                                colour(*n as f64).filled(),
                            )
                        }),
                )
                .map_err(&e)?;
            let circle = (0..=360).map(|d| {
                let a = (d as f64).to_radians();
                (r * a.cos(), r * a.sin())
            });
            chart
                .draw_series(LineSeries::new(circle, BLACK.mix(0.6).stroke_width(1)))
                .map_err(&e)?
                .label(format!("{r:.0} m radius"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.6)));
            chart
                .draw_series(std::iter::once(TriangleMarker::new(
                    (0.0, 0.0),
                    7,
                    BLACK.filled(),
                )))
                .map_err(&e)?
                .label("sensor")
                .legend(|(x, y)| TriangleMarker::new((x + 9, y), 5, BLACK.filled()));
            legend(&mut chart, SeriesLabelPosition::UpperRight, NAME)?;
        }
        // The colour bar: one scale for every panel.
        let mut chart = ChartBuilder::on(&bar_area)
            .margin_top(40)
            .margin_bottom(54)
            .margin_right(62)
            .right_y_label_area_size(1)
            .y_label_area_size(0)
            .build_cartesian_2d(0.0..1.0, (1.0..max).log_scale())
            .map_err(&e)?;
        let steps = 120;
        chart
            .draw_series((0..steps).map(|k| {
                let (a, b) = (
                    max.powf(k as f64 / steps as f64),
                    max.powf((k + 1) as f64 / steps as f64),
                );
                Rectangle::new([(0.0, a), (1.0, b)], colour(a).filled())
            }))
            .map_err(&e)?;
        let ticks: Vec<f64> = (0..=max.log10().floor() as i32)
            .map(|p| 10f64.powi(p))
            .collect();
        let area = chart.plotting_area();
        for t in ticks {
            let (px, py) = area.map_coordinate(&(1.0, t));
            bar_area
                .draw(&Text::new(
                    format!("{t}"),
                    (
                        px - area.get_base_pixel().0 + 6,
                        py - bar_area.get_base_pixel().1 - 7,
                    ),
                    (FONT, 13),
                ))
                .map_err(&e)?;
        }
        bar_area
            .draw(&Text::new("points per m²", (4, 14), (FONT, 14)))
            .map_err(&e)?;
        Ok(())
    })?;
    Ok(fig)
}

/// Points of each object against its distance; median and quartiles per 10 m.
pub fn points_per_object(stats: &[DatasetStats]) -> Result<Figure> {
    const NAME: &str = "points-per-object";
    let mut fig = Figure::blank(NAME, 900, 560);
    let radius = stats.iter().map(|s| s.radius_m).fold(0.0, f64::max);
    let max = stats
        .iter()
        .flat_map(|s| s.figures.objects.iter().map(|o| o.points))
        .max()
        .unwrap_or(10)
        .max(10) as f64;
    with_area(&mut fig, |root| {
        let e = draw_err(NAME);
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Points per inserted object against its distance",
                (FONT, 22).into_font().style(FontStyle::Bold),
            )
            .margin(16)
            .x_label_area_size(46)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..radius, (1.0..max * 1.5).log_scale())
            .map_err(&e)?;
        plot_axes(
            &mut chart,
            "distance of the object centre from the sensor (m)",
            "points on the object (log scale)",
            true,
            NAME,
        )?;
        for (k, s) in stats.iter().enumerate() {
            let c = SERIES[k % 2];
            chart
                .draw_series(
                    s.figures.objects.iter().map(|o| {
                        Circle::new((o.distance_m, o.points as f64), 3, c.mix(0.35).filled())
                    }),
                )
                .map_err(&e)?
                .label(format!("{}: objects", s.title()))
                .legend(move |(x, y)| Circle::new((x + 9, y), 4, c.mix(0.5).filled()));
            // Medians at the bin centres, quartiles as whiskers (offset so two sets show).
            let shift = (k as f64 - (stats.len() as f64 - 1.0) / 2.0) * 0.8;
            let bins: Vec<_> = s
                .points_per_object
                .iter()
                .filter_map(|b| Some(((b.from_m + b.to_m) / 2.0 + shift, b.q1?, b.median?, b.q3?)))
                .collect();
            chart
                .draw_series(bins.iter().map(|&(x, q1, _, q3)| {
                    PathElement::new(vec![(x, q1.max(1.0)), (x, q3.max(1.0))], c.stroke_width(3))
                }))
                .map_err(&e)?;
            chart
                .draw_series(LineSeries::new(
                    bins.iter().map(|&(x, _, m, _)| (x, m.max(1.0))),
                    c.stroke_width(3),
                ))
                .map_err(&e)?
                .label(format!(
                    "{}: median and quartiles per {POINTS_BIN_M:.0} m",
                    s.title()
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3))
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, NAME)?;
        Ok(())
    })?;
    Ok(fig)
}

/// How many objects lie at each distance, one bar per dataset and bin.
pub fn object_distance(stats: &[DatasetStats]) -> Result<Figure> {
    const NAME: &str = "object-distance";
    let mut fig = Figure::blank(NAME, 900, 500);
    let radius = stats.iter().map(|s| s.radius_m).fold(0.0, f64::max);
    let max = stats
        .iter()
        .flat_map(|s| s.object_distance.iter().map(|b| b.objects))
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    with_area(&mut fig, |root| {
        let e = draw_err(NAME);
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Distance of the inserted objects from the sensor",
                (FONT, 22).into_font().style(FontStyle::Bold),
            )
            .margin(16)
            .x_label_area_size(46)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..radius, 0.0..max * 1.15)
            .map_err(&e)?;
        plot_axes(
            &mut chart,
            "distance of the object centre (m)",
            "objects",
            false,
            NAME,
        )?;
        let n = stats.len() as f64;
        for (k, s) in stats.iter().enumerate() {
            let c = SERIES[k % 2];
            chart
                .draw_series(s.object_distance.iter().map(|b| {
                    let w = (b.to_m - b.from_m) * 0.8 / n;
                    let x0 = b.from_m + (b.to_m - b.from_m) * 0.1 + k as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w, b.objects as f64)], c.filled())
                }))
                .map_err(&e)?
                .label(format!("{} ({} objects)", s.title(), s.objects))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft, NAME)?;
        Ok(())
    })?;
    Ok(fig)
}

/// Column spans [a, b) and rows [top, bottom) of an object in the range image.
#[derive(Debug, PartialEq)]
struct Outline {
    spans: Vec<(usize, usize)>,
    top: usize,
    bottom: usize,
}

/// A scan's range image as the sensor saw it: the nearest point of each cell.
struct RangeImage {
    h: usize,
    w: usize,
    intensity: Vec<f32>,
    label: Vec<u16>,
    filled: Vec<bool>,
    instance: Vec<u16>,
}

impl RangeImage {
    fn new(p: &Projection, points: &[Point], labels: &[Label], anomaly: u16) -> Self {
        let nearest = p.nearest_points(points);
        let of = |i: usize| labels[i];
        RangeImage {
            h: p.h,
            w: p.w,
            intensity: nearest
                .iter()
                .map(|n| n.map_or(0.0, |(i, _)| points[i][3]))
                .collect(),
            label: nearest
                .iter()
                .map(|n| n.map_or(0, |(i, _)| of(i).semantic()))
                .collect(),
            filled: nearest.iter().map(Option::is_some).collect(),
            instance: nearest
                .iter()
                .map(|n| {
                    n.map_or(0, |(i, _)| {
                        let l = of(i);
                        if l.semantic() == anomaly {
                            l.instance()
                        } else {
                            0
                        }
                    })
                })
                .collect(),
        }
    }

    /// The cells of an instance, as column spans and a row span; an object across the ±180°
    /// seam gets two column spans.
    fn outline(&self, instance: u16) -> Option<Outline> {
        let cells: Vec<usize> = (0..self.h * self.w)
            .filter(|&c| self.instance[c] == instance)
            .collect();
        let (top, bottom) = (
            cells.iter().map(|c| c / self.w).min()?,
            cells.iter().map(|c| c / self.w).max()? + 1,
        );
        let cols: Vec<usize> = cells.iter().map(|c| c % self.w).collect();
        let (lo, hi) = (*cols.iter().min()?, *cols.iter().max()?);
        if hi - lo <= self.w / 2 {
            return Some(Outline {
                spans: vec![(lo, hi + 1)],
                top,
                bottom,
            });
        }
        // Across the seam: the columns left of the middle continue the ones right of it.
        let left_max = cols.iter().filter(|&&c| c < self.w / 2).max()?;
        let right_min = cols.iter().filter(|&&c| c >= self.w / 2).min()?;
        Some(Outline {
            spans: vec![(0, left_max + 1), (*right_min, self.w)],
            top,
            bottom,
        })
    }
}

/// The showcase scan of the first dataset (and the same scan of the second, if it has it):
/// remission and labels, each object outlined and named.
pub fn range_image(stats: &[DatasetStats]) -> Result<Figure> {
    const NAME: &str = "range-image";
    let first = &stats[0];
    let Some(showcase) = first.figures.showcase.clone() else {
        // No scan has an object: the figure says so rather than being left out.
        let mut fig = Figure::blank(NAME, 900, 120);
        with_area(&mut fig, |root| {
            root.draw(&Text::new(
                format!("{}: no scan has an inserted object", first.title()),
                (20, 50),
                (FONT, 20),
            ))
            .map_err(draw_err(NAME))
        })?;
        return Ok(fig);
    };
    let key = showcase.key();
    struct Strip {
        title: String,
        img: RangeImage,
        objects: Vec<(u16, String)>,
        labels: LabelTable,
        fov: (f64, f64),
    }
    let mut strips = Vec::new();
    for s in stats {
        let ds = DatasetJson::read(&s.path)?;
        let sensor = ds.manifest_file(&s.path)?.sensor;
        let scan =
            crate::layout::list_scans(&s.path, crate::manifest::BaseLayout::Semantickitti, None)?
                .into_iter()
                .find(|r| r.key() == key);
        let Some(scan) = scan else { continue };
        let line = read_insertions(&s.path)?
            .into_iter()
            .find(|l| l.scan == key)
            .ok_or_else(|| {
                Error::invalid(
                    s.path.join(crate::dataset::INSERTIONS),
                    format!("no line for {key}"),
                )
            })?;
        let (points, labels) = read_labeled_scan(&scan.scan, &scan.labels)?;
        strips.push(Strip {
            title: s.title(),
            img: RangeImage::new(&Projection::new(&sensor), &points, &labels, s.anomaly_label),
            objects: line
                .objects
                .iter()
                .map(|o| (o.instance, o.class.clone()))
                .collect(),
            labels: ds.labels(&s.path)?,
            fov: (sensor.fov_down_deg, sensor.fov_up_deg),
        });
    }
    let (h, w) = (strips[0].img.h, strips[0].img.w);
    let row_px = 160usize.div_ceil(h);
    let (left, right, top, bottom) = (64u32, 24u32, 34u32, 44u32);
    let panel_h = (h * row_px) as u32 + top + bottom;
    let width = w as u32 + left + right;
    let mut fig = Figure::blank(NAME, width, 44 + panel_h * 2 * strips.len() as u32);
    with_area(&mut fig, |root| {
        let e = draw_err(NAME);
        let body = root
            .titled(
                &format!("Range image of scan {key}, objects outlined"),
                (FONT, 22).into_font().style(FontStyle::Bold),
            )
            .map_err(&e)?;
        let panels = body.split_evenly((2 * strips.len(), 1));
        for (k, strip) in strips.iter().enumerate() {
            let img = &strip.img;
            let scale = {
                let mut v: Vec<f32> = (0..h * w)
                    .filter(|&c| img.filled[c])
                    .map(|c| img.intensity[c])
                    .collect();
                v.sort_by(f32::total_cmp);
                v.get(v.len().saturating_sub(1) * 99 / 100)
                    .copied()
                    .unwrap_or(1.0)
                    .max(1e-6)
            };
            let colours = |c: usize, remission: bool| -> [u8; 3] {
                if !img.filled[c] {
                    return [0, 0, 0];
                }
                if remission {
                    return crate::math::plasma((img.intensity[c] / scale) as f64);
                }
                strip
                    .labels
                    .labels
                    .iter()
                    .find(|l| l.id == img.label[c])
                    .map_or([128, 128, 128], |l| l.color)
            };
            for (j, remission) in [true, false].into_iter().enumerate() {
                let area = &panels[2 * k + j];
                let what = if remission {
                    "remission (colour: 0 to the scan's 99th percentile)"
                } else {
                    "labels (class colours)"
                };
                let (el_lo, el_hi) = strip.fov;
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{}: {what}", strip.title), (FONT, 15))
                    .margin_left(4)
                    .margin_right(right)
                    .x_label_area_size(bottom - 10)
                    .y_label_area_size(left - 4)
                    .build_cartesian_2d(-180.0..180.0, el_lo..el_hi)
                    .map_err(&e)?;
                chart
                    .configure_mesh()
                    .disable_mesh()
                    .x_labels(13)
                    .x_label_formatter(&|x: &f64| {
                        format!("{:.0}°", if x.abs() < 0.5 { 0.0 } else { -*x })
                    })
                    .y_label_formatter(&|y| format!("{y:.0}°"))
                    .x_desc("azimuth")
                    .y_desc("elevation")
                    .label_style((FONT, 12))
                    .axis_desc_style((FONT, 13))
                    .draw()
                    .map_err(&e)?;
                // The raster, resampled to the plot's pixels (nearest cell).
                let (pw, ph) = chart.plotting_area().dim_in_pixel();
                let mut raster = Vec::with_capacity((pw * ph * 3) as usize);
                for py in 0..ph as usize {
                    let v = (py * h / ph as usize).min(h - 1);
                    for px in 0..pw as usize {
                        let u = (px * w / pw as usize).min(w - 1);
                        raster.extend_from_slice(&colours(v * w + u, remission));
                    }
                }
                let elem = BitMapElement::with_owned_buffer((-180.0, el_hi), (pw, ph), raster)
                    .ok_or_else(|| Error::usage("range image raster has the wrong size"))?;
                chart.draw_series(std::iter::once(elem)).map_err(&e)?;
                let row_el = |v: usize| el_hi - (el_hi - el_lo) * v as f64 / h as f64;
                // Column c spans azimuth 180° - 360° c / W (leftwards); x is minus the azimuth.
                let col_x = |c: f64| 360.0 * c / w as f64 - 180.0;
                for (instance, class) in &strip.objects {
                    let Some(Outline {
                        spans,
                        top: top_row,
                        bottom: bottom_row,
                    }) = img.outline(*instance)
                    else {
                        continue;
                    };
                    for (a, b) in spans {
                        let (x0, x1) = (col_x(a as f64 - 3.0), col_x(b as f64 + 3.0));
                        let (y0, y1) = (row_el(bottom_row + 1), row_el(top_row.saturating_sub(1)));
                        chart
                            .draw_series(std::iter::once(Rectangle::new(
                                [(x0, y0), (x1, y1)],
                                WHITE.stroke_width(2),
                            )))
                            .map_err(&e)?;
                        chart
                            .draw_series(std::iter::once(Text::new(
                                class.clone(),
                                (x0, y1),
                                (FONT, 13).into_font().color(&WHITE).pos(
                                    plotters::style::text_anchor::Pos::new(
                                        plotters::style::text_anchor::HPos::Left,
                                        plotters::style::text_anchor::VPos::Bottom,
                                    ),
                                ),
                            )))
                            .map_err(&e)?;
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(fig)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_outline_across_the_seam_has_two_spans() {
        let mut img = RangeImage {
            h: 4,
            w: 16,
            intensity: vec![0.0; 64],
            label: vec![0; 64],
            filled: vec![true; 64],
            instance: vec![0; 64],
        };
        for c in [16, 17, 31, 47] {
            img.instance[c] = 5;
        }
        assert_eq!(
            img.outline(5),
            Some(Outline {
                spans: vec![(0, 2), (15, 16)],
                top: 1,
                bottom: 3
            })
        );
        img.instance = vec![0; 64];
        for c in [20, 22, 38] {
            img.instance[c] = 7;
        }
        assert_eq!(
            img.outline(7),
            Some(Outline {
                spans: vec![(4, 7)],
                top: 1,
                bottom: 3
            })
        );
        assert_eq!(img.outline(9), None);
    }
}
