//! nuScenes as it is on disk: a real LIDAR_TOP sweep converted here the way PRBonn's
//! nuscenes2kitti converts it (first 4 of its 5 floats, scene folder `scene['name'][6:]`,
//! `{:06d}.bin` / `.label`), generated through the nuScenes manifest, and written with the folder
//! names the paper's loader (SiMoM0/LIDO `dataloader/nuscenes.py`) opens.

mod common;

use std::path::Path;

use common::*;
use lidar_ood::dataset::{read_insertions, DatasetJson};
use lidar_ood::io::{read_scan, Label};
use lidar_ood::manifest::Manifest;

const SWEEP: &str =
    "nuscenes/samples/LIDAR_TOP/n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin";

/// The validation scenes of LIDO's `config/labels/nuscenes.yaml` (`split: valid`), as integers.
const LIDO_VALID: [u32; 150] = [
    3, 12, 13, 14, 15, 16, 17, 18, 35, 36, 38, 39, 92, 93, 94, 95, 96, 97, 98, 99, 100, 101, 102,
    103, 104, 105, 106, 107, 108, 109, 110, 221, 268, 269, 270, 271, 272, 273, 274, 275, 276, 277,
    278, 329, 330, 331, 332, 344, 345, 346, 519, 520, 521, 522, 523, 524, 552, 553, 554, 555, 556,
    557, 558, 559, 560, 561, 562, 563, 564, 565, 625, 626, 627, 629, 630, 632, 633, 634, 635, 636,
    637, 638, 770, 771, 775, 777, 778, 780, 781, 782, 783, 784, 794, 795, 796, 797, 798, 799, 800,
    802, 904, 905, 906, 907, 908, 909, 910, 911, 912, 913, 914, 915, 916, 917, 919, 920, 921, 922,
    923, 924, 925, 926, 927, 928, 929, 930, 931, 962, 963, 966, 967, 968, 969, 971, 972, 1059,
    1060, 1061, 1062, 1063, 1064, 1065, 1066, 1067, 1068, 1069, 1070, 1071, 1072, 1073,
];

#[test]
fn manifest_lists_lidos_validation_scenes_as_nuscenes2kitti_names_them() {
    let m = Manifest::load("nuscenes-ood").unwrap();
    let want: Vec<String> = LIDO_VALID.iter().map(|n| format!("{n:04}")).collect();
    assert_eq!(m.file.base.sequences, want);
}

/// The sweep as nuscenes2kitti writes it into `<base>/0003/`: x, y, z, intensity (raw 0-255,
/// or min-max normalised to 0-1 with `--normalize_remission`), and labels made here: driveable
/// surface (24) below 1.5 m under the sensor, manmade (28) elsewhere, no instances. The
/// converter's side files sit beside velodyne/ and labels/.
fn convert_sweep(real: &Path, base: &Path, normalize_remission: bool) {
    let bytes = std::fs::read(real.join(SWEEP)).unwrap();
    assert_eq!(bytes.len() % 20, 0);
    let f: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut pts: Vec<[f32; 4]> = f
        .chunks_exact(5)
        .map(|p| [p[0], p[1], p[2], p[3]])
        .collect();
    if normalize_remission {
        let (lo, hi) = pts
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
                (a.min(p[3]), b.max(p[3]))
            });
        for p in &mut pts {
            p[3] = (p[3] - lo) / (hi - lo);
        }
    }
    let scene = base.join("0003");
    std::fs::create_dir_all(scene.join("velodyne")).unwrap();
    std::fs::create_dir_all(scene.join("labels")).unwrap();
    let out: Vec<u8> = pts.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(scene.join("velodyne/000000.bin"), out).unwrap();
    let labels: Vec<u8> = pts
        .iter()
        .map(|p| Label::new(if p[2] < -1.5 { 24 } else { 28 }, 0).0)
        .flat_map(|l| l.to_le_bytes())
        .collect();
    std::fs::write(scene.join("labels/000000.label"), labels).unwrap();
    for side in [
        "poses.txt",
        "calib.txt",
        "files_mapping.txt",
        "lidar_tokens.txt",
    ] {
        std::fs::write(scene.join(side), "").unwrap();
    }
}

#[test]
fn a_real_sweep_laid_out_as_nuscenes2kitti_writes_it() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest_for(dir.path(), "nuscenes-ood", 1.0);
    let m = Manifest::load(s(&manifest)).unwrap();
    let modelnet = real.join("modelnet");
    let mut placed = 0;
    for normalize in [false, true] {
        let base = dir.path().join(format!("base-{normalize}"));
        convert_sweep(&real, &base, normalize);
        // The whole validation list is not there: say how many are missing and how to subset.
        let out = dir.path().join(format!("refused-{normalize}"));
        let e = run_err(&generate_cmd(
            s(&manifest),
            "single",
            &base,
            &modelnet,
            &out,
        ));
        assert!(e.contains("149 of the 150 listed sequences"), "{e}");
        assert!(e.contains("--sequences 0103,0916"), "{e}");
        let scan = read_scan(&base.join("0003/velodyne/000000.bin")).unwrap();
        let scan_mean = scan.iter().map(|p| p[3] as f64).sum::<f64>() / scan.len() as f64;
        let scan_max = scan.iter().map(|p| p[3]).fold(0.0f32, f32::max);
        for (split, seed) in [
            ("single", "1"),
            ("multi", "2"),
            ("single", "3"),
            ("multi", "4"),
        ] {
            let out = dir.path().join(format!("out-{normalize}-{split}-{seed}"));
            let mut args = generate_cmd(s(&manifest), split, &base, &modelnet, &out);
            args.extend(["--sequences", "0003", "--seed", seed]);
            run_ok(&args);
            let n = check_dataset(&m, split, &base, &out);
            placed += n;
            // Output folders are what LIDO opens: sequences/'{:04d}'.format(int(seq)).
            for e in std::fs::read_dir(out.join("sequences")).unwrap() {
                let name = e.unwrap().file_name().into_string().unwrap();
                assert_eq!(name, format!("{:04}", name.parse::<u32>().unwrap()));
            }
            assert!(out.join("sequences/0003/velodyne/000000.bin").is_file());
            assert!(out.join("sequences/0003/labels/000000.label").is_file());
            let ds = DatasetJson::read(&out).unwrap();
            assert_eq!(
                ds.identity.sequences,
                ["0003"],
                "the subset is the run's identity"
            );
            assert_eq!(ds.anomaly_label, 100);
            // Object intensity follows the scan's own scale (0-255 or 0-1), near its mean.
            let line = &read_insertions(&out).unwrap()[0];
            let k: usize = line.objects.iter().map(|o| o.points).sum();
            if k == 0 {
                continue;
            }
            let (pts, labels) = lidar_ood::io::read_labeled_scan(
                &out.join("sequences/0003/velodyne/000000.bin"),
                &out.join("sequences/0003/labels/000000.label"),
            )
            .unwrap();
            let obj: Vec<[f32; 4]> = (pts.iter().zip(&labels))
                .filter(|(_, l)| l.semantic() == 100)
                .map(|(p, _)| *p)
                .collect();
            assert_eq!(obj.len(), k);
            let mean = obj.iter().map(|p| p[3] as f64).sum::<f64>() / k as f64;
            assert!(
                mean > 0.1 * scan_mean && mean < 5.0 * scan_mean,
                "normalised {normalize}: object mean intensity {mean}, scan mean {scan_mean}"
            );
            assert!(obj.iter().all(|p| p[3] >= 0.0 && p[3] <= scan_max));
        }
    }
    assert!(
        placed >= 2,
        "only {placed} objects placed on the real sweep"
    );
}

/// The real sweep is stored firing by firing (a slot per laser and firing, nuScenes's own
/// order). In every mode each object point takes the slot of the firing it hides (the return
/// behind it, or the no-return placeholder there; through the range image, the firings whose
/// beams fall in the object's cells), so an output sweep is its base point for point, with
/// object points in some slots: the same length, the same period, the same rings; its
/// intensities on the sweep's own grid (whole numbers, or k / 255 normalised).
#[test]
fn objects_take_the_slots_of_a_real_sweeps_firings_in_every_mode() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest_for(dir.path(), "nuscenes-ood", 1.0);
    let modelnet = real.join("modelnet");
    let mut objects = 0;
    for normalize in [false, true] {
        let base = dir.path().join(format!("base-{normalize}"));
        convert_sweep(&real, &base, normalize);
        let bin = base.join("0003/velodyne/000000.bin");
        let stored = read_scan(&bin).unwrap();
        let sensor = lidar_ood::rings::estimate(&stored).unwrap();
        assert_eq!(sensor.source, lidar_ood::rings::RingSource::FiringOrder);
        let values: std::collections::BTreeSet<u32> =
            stored.iter().map(|p| p[3].to_bits()).collect();
        assert!(stored_firing_by_firing(&stored, 32));
        for mode in ["range-image", "raycast", "raycast-moving"] {
            for seed in ["1", "2", "3"] {
                let out = dir.path().join(format!("{normalize}-{mode}-{seed}"));
                let mut a = generate_cmd(s(&manifest), "multi", &base, &modelnet, &out);
                a.extend(["--sequences", "0003", "--sampling", mode, "--seed", seed]);
                run_ok(&a);
                let o = out.join("sequences/0003");
                let (pts, labels) = lidar_ood::io::read_labeled_scan(
                    &o.join("velodyne/000000.bin"),
                    &o.join("labels/000000.label"),
                )
                .unwrap();
                assert_eq!(pts.len(), stored.len(), "{mode}: the sweep's length");
                for (i, (p, l)) in pts.iter().zip(&labels).enumerate() {
                    if l.semantic() == 100 {
                        objects += 1;
                        assert!(
                            values.contains(&p[3].to_bits()),
                            "{mode}: intensity {} is not one the sweep writes",
                            p[3]
                        );
                    } else {
                        assert_eq!(p, &stored[i], "{mode}: slot {i} moved");
                    }
                }
                let again = lidar_ood::rings::estimate(&pts).unwrap();
                assert_eq!(again.source, sensor.source);
                assert_eq!(again.rings.len(), sensor.rings.len());
                // The same rings, read back as the sensor the mode samples with has them: the
                // still one in raycast, the moving one (the car moved 0.43 m over this sweep)
                // in raycast-moving and range-image (whose objects take the firings' own
                // beams). A still sensor's models are only good to about 0.1° on this sweep
                // (its median static residual), and fragile: a lower ring whose returns all lie
                // on flat ground at one range cannot tell its h, and a few dozen object points
                // 4-5 m out on the moving sensor's beams let it tell one, which moves its θ by
                // up to 0.16° (seed 1 puts three objects 4.3-5.6 m out). Read back this way,
                // the rings move by at most 0.034° in these draws.
                if mode == "raycast" {
                    for (a, b) in again.rings.iter().zip(&sensor.rings) {
                        assert!(
                            (a.elevation_deg - b.elevation_deg).abs() < 0.02,
                            "{mode}: ring at {} read back at {}",
                            b.elevation_deg,
                            a.elevation_deg
                        );
                    }
                } else {
                    let m0 = lidar_ood::rings::sweep_motion(&stored, &sensor).unwrap();
                    let m1 = lidar_ood::rings::sweep_motion(&pts, &again).unwrap();
                    assert!(m1.explains_the_rings());
                    for k in 0..sensor.rings.len() {
                        let (was, now) = (m0.rings[k][0].to_degrees(), m1.rings[k][0].to_degrees());
                        assert!(
                            (now - was).abs() < 0.05,
                            "{mode}: ring {k} of the moving sensor at {was} read back at {now}"
                        );
                    }
                }
            }
        }
    }
    assert!(
        objects >= 100,
        "only {objects} object points on the real sweep"
    );
}

/// `raycast` casts from where the sweep started, so on the real sweep (the car moved 0.43 m)
/// its objects lie off the moving sensor's rings, and a rule reading the rings off the file
/// finds them (AUROC 83 / AP 9 % on 30 copies, chance 1.1 %). With effects their points are put
/// on their lasers' moving beams, off them as the laser's returns at their range lie, and still
/// take the slots of the firings they hide: every other slot keeps its bytes.
#[test]
fn raycast_objects_on_a_real_sweep_lie_on_the_moving_sensors_rings_with_effects() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest_for(dir.path(), "nuscenes-ood", 1.0);
    let base = dir.path().join("base");
    convert_sweep(&real, &base, false);
    let scene = base.join("0003");
    for i in 1..12 {
        for (sub, ext) in [("velodyne", "bin"), ("labels", "label")] {
            std::fs::copy(
                scene.join(format!("{sub}/000000.{ext}")),
                scene.join(format!("{sub}/{i:06}.{ext}")),
            )
            .unwrap();
        }
    }
    let stored = read_scan(&scene.join("velodyne/000000.bin")).unwrap();
    let modelnet = real.join("modelnet");
    let rule = |effects: &str| {
        let out = dir.path().join(effects);
        generate_multi(
            &manifest, &base, &modelnet, &out, "0003", "raycast", effects,
        );
        let o = out.join("sequences/0003");
        for i in 0..12 {
            let (pts, labels) = lidar_ood::io::read_labeled_scan(
                &o.join(format!("velodyne/{i:06}.bin")),
                &o.join(format!("labels/{i:06}.label")),
            )
            .unwrap();
            assert_eq!(pts.len(), stored.len(), "{effects}: the sweep's length");
            for (k, (p, l)) in pts.iter().zip(&labels).enumerate() {
                if l.semantic() != 100 {
                    assert_eq!(p, &stored[k], "{effects}: slot {k} of scan {i} moved");
                }
            }
        }
        let report = audit_json(&out, &[]);
        let detector = |name: &str| {
            let d = report["detectors"]
                .as_array()
                .unwrap()
                .iter()
                .find(|d| d["name"] == name)
                .unwrap()
                .clone();
            eprintln!(
                "raycast {effects}: {name} {d} (chance AP {})",
                report["chance_ap"]
            );
            (d["auroc"].as_f64().unwrap(), d["ap"].as_f64().unwrap())
        };
        (detector("ring-residual"), detector("intensity-rarity"))
    };
    let ((plain_auroc, plain_ap), (plain_rarity, _)) = rule("none");
    let ((auroc, ap), (rarity, rarity_ap)) = rule("scan");
    assert!(
        plain_auroc > 75.0 && plain_ap > 4.0,
        "{plain_auroc} / {plain_ap}"
    );
    assert!(auroc <= 65.0 && ap <= 2.0, "{auroc} / {ap}");
    // The sweep's values are skewed (mean 19.85, geometric mean 12.37): objects scaled to its
    // mean (the paper's mode) read where its values are sparse, and how common a value is
    // finds them; with effects they read at its typical level (§5b) and it does not.
    assert!(plain_rarity > 62.0, "{plain_rarity}");
    assert!(rarity <= 58.0 && rarity_ap <= 2.0, "{rarity} / {rarity_ap}");
}
