//! How well a generated dataset's objects follow the beams of their scans (the measure of the
//! `raycast` fidelity mode, issue 12): per scan with objects, the base scan's rings are
//! estimated (`lidar_ood::rings`), then the ring residual of object points against the scan's
//! own points 4-50 m away, and the objects' points per degree on a ring against the base
//! scan's on the same ring.
//!
//!     cargo run --release --example fidelity -- --base BASE --dataset OOD_DIR

use std::path::PathBuf;

use lidar_ood::dataset::{read_insertions, DatasetJson};
use lidar_ood::io::{read_labeled_scan, read_scan, Point};
use lidar_ood::layout::list_scans;
use lidar_ood::manifest::BaseLayout;

#[derive(clap::Parser)]
struct Args {
    #[arg(long)]
    base: PathBuf,
    #[arg(long)]
    dataset: PathBuf,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() -> lidar_ood::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let ds = DatasetJson::read(&args.dataset)?;
    let manifest = ds.manifest(&args.dataset)?;
    let base: std::collections::BTreeMap<String, _> =
        list_scans(&args.base, manifest.file.base.layout, None)?
            .into_iter()
            .map(|s| (s.key(), s))
            .collect();
    let out: std::collections::BTreeMap<String, _> =
        list_scans(&args.dataset, BaseLayout::Semantickitti, None)?
            .into_iter()
            .map(|s| (s.key(), s))
            .collect();
    let (mut real, mut object, mut density) = (Vec::new(), Vec::new(), Vec::new());
    let mut points = 0;
    for line in read_insertions(&args.dataset)? {
        if line.objects.is_empty() {
            continue;
        }
        let b = read_scan(&base[&line.scan].scan)?;
        let est = lidar_ood::rings::estimate(&b).map_err(|e| e.in_scan(&base[&line.scan].scan))?;
        let o = &out[&line.scan];
        let (pts, labels) = read_labeled_scan(&o.scan, &o.labels)?;
        let kept: Vec<Point> = pts
            .iter()
            .zip(&labels)
            .filter(|(_, l)| l.semantic() != ds.anomaly_label)
            .map(|(p, _)| *p)
            .collect();
        let objects: Vec<Vec<Point>> = line
            .objects
            .iter()
            .map(|rec| {
                pts.iter()
                    .zip(&labels)
                    .filter(|(_, l)| {
                        l.semantic() == ds.anomaly_label && l.instance() == rec.instance
                    })
                    .map(|(p, _)| *p)
                    .collect()
            })
            .collect();
        let slices: Vec<&[Point]> = objects.iter().map(Vec::as_slice).collect();
        let f = est.fidelity(&b, &kept, &slices);
        real.push(f.real_residual_deg);
        object.push(f.object_residual_deg);
        if let Some(d) = f.density_ratio {
            density.push(d);
        }
        points += f.object_points;
    }
    let (r, o) = (median(&mut real), median(&mut object));
    println!(
        "{} {} ({:?} sampling): {} scans with objects, {points} object points",
        ds.identity.dataset,
        ds.identity.split,
        ds.identity.sampling,
        real.len()
    );
    println!("  ring residual, median of the per-scan medians: real points {r:.4}°, object points {o:.4}° ({:.2}x)", o / r);
    println!(
        "  object density on a ring against the base scan's, median: {:.2}x",
        median(&mut density)
    );
    Ok(())
}
