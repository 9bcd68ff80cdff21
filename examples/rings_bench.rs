//! Speed of the sensor estimate (`rings::estimate`) per scan, by where the rings come from:
//! the stored order (KITTI's turns, nuScenes's firings) against the same scans shuffled, whose
//! rings are clustered from their elevations. Synthetic scans of the three built-in sensors:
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
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    println!("| sensor | stored order | ms/scan | shuffled: clustered | ms/scan |");
    println!("|---|---|---|---|---|");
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
            "| {sensor} | {} scans | {ordered_ms:.1} | {clustered} of {} | {shuffled_ms:.1} |",
            scans.len(),
            shuffled.len()
        );
    }
}
