//! Speed of the sensor estimate (`rings::estimate`) per scan, by where the rings come from:
//! the stored order (KITTI's turns, nuScenes's firings) against the same scans shuffled, whose
//! rings are clustered from their elevations, and the sweep's motion fit (`sweep_motion`,
//! which `raycast-moving` runs per scan with objects). Synthetic scans of the three built-in
//! sensors, and with `--real DIR` the real scans of `../shared/data/real`:
//!
//!     cargo run --release --example rings_bench -- --scans 20

use std::time::Instant;

use lidar_ood::rings::{estimate, RingSource};
use lidar_ood::synth::{synthetic_scan, SensorProfile};
use rand::seq::SliceRandom;
use rand::SeedableRng;

#[derive(clap::Parser)]
struct Args {
    /// Synthetic scans per sensor.
    #[arg(long, default_value_t = 20)]
    scans: usize,
    /// The real sample data (`../shared/data/real`).
    #[arg(long)]
    real: Option<std::path::PathBuf>,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    println!("| sensor | stored order | ms/scan | shuffled: clustered | ms/scan | sweep motion ms/scan |");
    println!("|---|---|---|---|---|---|");
    for sensor in ["semantickitti", "semanticposs", "nuscenes"] {
        let profile = SensorProfile::builtin(sensor).expect("a built-in sensor");
        let scans: Vec<_> = (0..args.scans)
            .map(|i| synthetic_scan(&profile, 0, i).expect("a synthetic scan").0)
            .collect();
        let shuffled: Vec<Vec<_>> = scans
            .iter()
            .map(|p| {
                let mut order: Vec<usize> = (0..p.len()).collect();
                order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(p.len() as u64));
                order.into_iter().map(|i| p[i]).collect()
            })
            .collect();
        let time = |set: &[Vec<lidar_ood::io::Point>]| {
            let t = Instant::now();
            let mut found = 0;
            for p in set {
                // Best effort: a scan whose rings are not recovered is timed all the same.
                if let Ok(e) = estimate(p) {
                    found += (e.source == RingSource::ElevationClusters) as usize;
                }
            }
            (1e3 * t.elapsed().as_secs_f64() / set.len() as f64, found)
        };
        let (ordered_ms, _) = time(&scans);
        let (shuffled_ms, clustered) = time(&shuffled);
        println!(
            "| {sensor} | {} scans | {ordered_ms:.1} | {clustered} of {} | {shuffled_ms:.1} | {:.1} |",
            scans.len(),
            shuffled.len(),
            motion_ms(&scans)
        );
    }
    if let Some(real) = args.real {
        for (what, file) in [
            (
                "real SemanticKITTI",
                "semantickitti/sequences/00/velodyne/000000.bin",
            ),
            (
                "real raw KITTI",
                "kitti_object/training/velodyne/004139.bin",
            ),
        ] {
            let points = lidar_ood::io::read_scan(&real.join(file)).expect("a real scan");
            println!("| {what} | 1 scan | | | | {:.1} |", motion_ms(&[points]));
        }
    }
}

/// The sweep motion fit per scan, milliseconds (the estimate it needs not counted).
fn motion_ms(scans: &[Vec<lidar_ood::io::Point>]) -> f64 {
    let estimates: Vec<_> = scans.iter().map(|p| estimate(p).expect("rings")).collect();
    let t = Instant::now();
    for (p, e) in scans.iter().zip(&estimates) {
        std::hint::black_box(lidar_ood::rings::sweep_motion(p, e));
    }
    1e3 * t.elapsed().as_secs_f64() / scans.len() as f64
}
