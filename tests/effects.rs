//! `--sensor-effects scan` (issue "Sensor effects from the scan"), so far its range noise and
//! intensity response: on
//! the real KITTI scans the estimate is a property of the sensor (the same per ring in two
//! scans), the objects' surfaces become as noisy as the real objects' at the same range, the
//! smoothness rule stops finding them, `verify` regenerates the run, and the paper's mode is
//! untouched (its goldens are the other tests').

mod common;

use std::path::Path;

use common::*;
use lidar_ood::effects::RangeNoise;
use serde_json::Value;

fn ground(l: u16) -> bool {
    matches!(l, 40 | 44 | 48 | 49 | 60)
}

#[test]
fn the_range_noise_of_a_real_scans_rings_is_the_sensors() {
    let Some(real) = real_data() else { return };
    let dir = real.join("semantickitti/sequences/00");
    let noise: Vec<RangeNoise> = ["000000", "000001"]
        .iter()
        .map(|id| {
            let (p, l) = lidar_ood::io::read_labeled_scan(
                &dir.join(format!("velodyne/{id}.bin")),
                &dir.join(format!("labels/{id}.label")),
            )
            .unwrap();
            let sensor = lidar_ood::rings::estimate(&p).unwrap();
            RangeNoise::estimate(&p, &l, &sensor, ground).unwrap()
        })
        .collect();
    // Each ring that sees the ground is read from its own (the upper ones, looking above the
    // horizon, take the others' median): 4-25 mm, and the two scans, a tenth of a second
    // apart, agree laser by laser.
    let mut read = 0;
    for (k, (a, b)) in noise[0].sigma_m.iter().zip(&noise[1].sigma_m).enumerate() {
        assert!((0.004..0.025).contains(a), "ring {k}: {a}");
        if noise[0].triples[k] > 0 && noise[1].triples[k] > 0 {
            read += 1;
            assert!((a / b - 1.0).abs() < 0.2, "ring {k}: {a} and {b}");
        }
    }
    assert!(read >= 40, "only {read} rings read");
    let spread = |n: &RangeNoise| {
        let v = &n.sigma_m;
        v.iter().cloned().fold(0.0, f64::max) / v.iter().cloned().fold(1.0, f64::min)
    };
    assert!(
        spread(&noise[0]) > 1.8,
        "the lasers differ: {}",
        spread(&noise[0])
    );
    // Their rays drop on surfaces now and then, at about the same rate in both scans.
    let drops: Vec<f64> = ["000000", "000001"]
        .iter()
        .map(|id| {
            let p = lidar_ood::io::read_scan(&dir.join(format!("velodyne/{id}.bin"))).unwrap();
            let sensor = lidar_ood::rings::estimate(&p).unwrap();
            let mut r = lidar_ood::effects::RayDrop::estimate(&p, &sensor).rate;
            r.sort_by(f64::total_cmp);
            r[r.len() / 2]
        })
        .collect();
    eprintln!("median ray drop per ring: {drops:?}");
    assert!(drops.iter().all(|d| (0.001..0.1).contains(d)), "{drops:?}");
    assert!((drops[0] / drops[1] - 1.0).abs() < 0.3, "{drops:?}");
}

fn audit(dataset: &Path, base: &Path) -> Value {
    audit_json(dataset, &["--base", s(base)])
}

fn find<'a>(list: &'a Value, key: &str, name: &str) -> &'a Value {
    list.as_array()
        .unwrap()
        .iter()
        .find(|d| d[key] == name)
        .unwrap_or_else(|| panic!("no {name}"))
}

#[test]
fn objects_with_the_scans_range_noise_are_as_rough_as_real_ones_and_verify() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let inputs = real_kitti(&real, dir.path());
    let (base, modelnet) = (inputs.base.clone(), inputs.modelnet.clone());
    let generate = |out: &Path, effects: &str| inputs.generate(out, "raycast-moving", effects);
    let (plain, rough) = (dir.path().join("plain"), dir.path().join("rough"));
    let like_cars = dir.path().join("like-cars");
    generate(&plain, "none");
    generate(&rough, "scan");
    generate(&like_cars, "scan-objects");
    let (a, b) = (audit(&plain, &base), audit(&rough, &base));
    let c = audit(&like_cars, &base);
    let noise = |r: &Value, k: &str| {
        find(&r["objects"]["cues"], "cue", "surface-noise")[k]
            .as_f64()
            .unwrap()
    };
    eprintln!(
        "surface noise, inserted / real mm: plain {:.2} / {:.2}, scan {:.2} / {:.2}",
        noise(&a, "inserted_median"),
        noise(&a, "real_median"),
        noise(&b, "inserted_median"),
        noise(&b, "real_median")
    );
    // Perfect surfaces before (a tenth of the real objects' roughness, range-matched), about
    // the real objects' after: 0.67x here (7.4 against 11.2 mm; 1.15x on docs/audit.md's 30
    // scans, whose range bins weigh other cars).
    assert!(noise(&a, "inserted_median") < 0.2 * noise(&a, "real_median"));
    let ratio = noise(&b, "inserted_median") / noise(&b, "real_median");
    assert!((0.5..=1.5).contains(&ratio), "surface noise ratio {ratio}");
    // Against the real surfaces at the same range, the bound: 0.8-1.25x on the
    // allowed ground the noise is read on, from 0.04x without effects (0.94x on docs/audit.md's
    // 30 scans; 0.84x against every real label, vegetation's and terrain's roughness among them);
    // and the ring residual to the moving sensor's rings, the bound too (0.95x there,
    // 0.91x on these 12: each object point lies off its ring as the ring's returns at its range
    // do; 0.82x and 0.79x with the rays' own elevations).
    let surface = |d: &Path| {
        let f = lidar_ood::fidelity::measure(&base, d).unwrap();
        let n = f.surface_noise_mm.unwrap();
        let [real_ring, object_ring] = f.moving_residual_deg.unwrap();
        (
            n.objects / n.ground.unwrap(),
            n.objects / n.every_label,
            object_ring / real_ring,
        )
    };
    let (plain_noise, _, _) = surface(&plain);
    let (rough_noise, rough_all, rough_ring) = surface(&rough);
    eprintln!(
        "against the real surfaces: noise plain {plain_noise:.2}x, scan {rough_noise:.2}x \
         (every label {rough_all:.2}x); ring residual scan {rough_ring:.2}x"
    );
    assert!(plain_noise < 0.2, "{plain_noise}");
    assert!((0.8..=1.25).contains(&rough_noise), "{rough_noise}");
    assert!((0.8..=1.25).contains(&rough_ring), "{rough_ring}");
    // The objects now read 0 sometimes, and vary more, as the scan's sensor does at their
    // level (still far from the real cars, which are darker: PROTOCOL.md §5b).
    let cue =
        |r: &Value, c: &str, k: &str| find(&r["objects"]["cues"], "cue", c)[k].as_f64().unwrap();
    // ... and lose firings as the scan's rings do on their surfaces.
    assert!(cue(&b, "return-rate", "inserted_median") < cue(&a, "return-rate", "inserted_median"));
    assert_eq!(cue(&a, "zero-share", "inserted_median"), 0.0);
    assert!(cue(&b, "zero-share", "inserted_median") > 0.0);
    assert!(
        cue(&b, "intensity-cv", "inserted_median") > cue(&a, "intensity-cv", "inserted_median")
    );
    // With the response read on the scan's real objects (`scan-objects`) they read 0 as often
    // as the real cars do, vary as much and lose firings in holes as the cars do: the first
    // two cues stop telling them apart, and return rate tells less.
    // One cue with `scan` and `scan-objects`, against the real objects.
    let both = |k: &str| {
        eprintln!(
            "{k}: scan {:.4} (AUROC {:.2}), scan-objects {:.4} (AUROC {:.2}), real {:.4}",
            cue(&b, k, "inserted_median"),
            cue(&b, k, "auroc"),
            cue(&c, k, "inserted_median"),
            cue(&c, k, "auroc"),
            cue(&c, k, "real_median")
        )
    };
    both("return-rate");
    assert!(cue(&c, "return-rate", "inserted_median") < cue(&b, "return-rate", "inserted_median"));
    assert!(cue(&c, "return-rate", "auroc") < cue(&b, "return-rate", "auroc"));
    // Each ring takes a real ring's holes stretched over it: 0.66 here, where the real holes
    // at their size in firings (a car's windows, which seldom fit on a chair) gave 0.74-0.84
    // on docs/audit.md's 30 scans.
    assert!(cue(&c, "return-rate", "auroc") <= 0.72);
    // ... and lie off their rings' beams as the real objects' returns do (the beams' fit is the
    // ground's): 0.73 here with `scan`'s, the scan's returns' at their range (the road's
    // mostly, which the beams' fit is nearest).
    both("ring-residual");
    assert!(cue(&c, "ring-residual", "auroc") < cue(&b, "ring-residual", "auroc"));
    assert!(cue(&c, "ring-residual", "auroc") <= 0.65);
    // Each object reads as one real object of its range and size does, so the medians of
    // these few objects wander more than one pooled share's did (0.81x here, 0.72x on the
    // docs/audit.md's 30 scans).
    for k in ["zero-share", "intensity-cv"] {
        both(k);
        assert!(cue(&b, k, "auroc") > 0.9, "{k}");
        let ratio = cue(&c, k, "inserted_median") / cue(&c, k, "real_median");
        assert!(
            (0.5..=2.0).contains(&ratio),
            "{k}: {ratio}x the real objects'"
        );
        assert!(cue(&c, k, "auroc") <= 0.7, "{k}");
    }
    // ... and they differ from each other as the real ones do: one dark, one light, where one
    // share pooled over the real objects' returns gave every object the same (interquartile
    // range 0.11 against the real objects' 0.45 on the 30 scans; 0.50 now).
    let spread = |inserted: bool| {
        let mut v: Vec<f64> = (c["objects"]["objects"].as_array().unwrap().iter())
            .filter(|o| o["inserted"] == inserted)
            .filter_map(|o| o["zero_share"].as_f64())
            .collect();
        v.sort_by(f64::total_cmp);
        v[3 * v.len() / 4] - v[v.len() / 4]
    };
    let (inserted_iqr, real_iqr) = (spread(true), spread(false));
    let off_median = cue(&c, "zero-share", "spread_auroc");
    eprintln!(
        "zero share interquartile range: inserted {inserted_iqr:.3}, real {real_iqr:.3}; \
         spread AUROC {off_median:.2}"
    );
    assert!(
        inserted_iqr >= 0.5 * real_iqr,
        "{inserted_iqr} vs {real_iqr}"
    );
    // The audit's spread AUROC of the zero share (0.60-0.66 with one pooled share, over three
    // seeds on the 30 scans; 0.53-0.56 now).
    assert!(off_median <= 0.65, "{off_median}");
    let ds: Value =
        serde_json::from_str(&std::fs::read_to_string(like_cars.join("dataset.json")).unwrap())
            .unwrap();
    assert_eq!(ds["identity"]["sensor_effects"], "scan-objects");
    // The bar on the point rules: with the scan's effects no rule of one line finds
    // the objects at AP above 2 %. Their AUROC: on docs/audit.md's 30 scans every rule that reads
    // geometry or beams is at 60 or below, and the two that read intensity values are not
    // (intensity-rarity 62.65, in 58.01-66.99 over resamples of the scans; intensity-step
    // 60.16): the paper's reflectivity table makes a bathtub 1.46x the scan's level, where its
    // values are sparse. These 12 scans hold fewer objects, and their geometry reads higher:
    // low-elevation 62.5, the floor for file position (62.7); rarity 65.2, intensity-step 67.8.
    for d in b["detectors"].as_array().unwrap() {
        let (auroc, ap) = (d["auroc"].as_f64().unwrap(), d["ap"].as_f64().unwrap());
        eprintln!(
            "scan: {:<24} AUROC {auroc:6.2} AP {ap:5.2}",
            d["name"].as_str().unwrap()
        );
    }
    for d in b["detectors"].as_array().unwrap() {
        let (auroc, ap) = (d["auroc"].as_f64().unwrap(), d["ap"].as_f64().unwrap());
        let on_values =
            ["intensity-rarity", "intensity-step"].contains(&d["name"].as_str().unwrap());
        assert!(ap <= 2.0, "{d}");
        assert!(auroc <= if on_values { 70.0 } else { 65.0 }, "{d}");
    }
    // The smoothness rule no longer finds them.
    let smooth = |r: &Value| find(&r["detectors"], "name", "smoothness").clone();
    eprintln!("smoothness: plain {}, scan {}", smooth(&a), smooth(&b));
    assert!(smooth(&b)["ap"].as_f64().unwrap() <= 2.0, "{}", smooth(&b));
    assert!(
        smooth(&b)["auroc"].as_f64().unwrap() <= 60.0,
        "{}",
        smooth(&b)
    );
    // The run records the option, is refused as another run's, and verify regenerates it.
    let ds: Value =
        serde_json::from_str(&std::fs::read_to_string(rough.join("dataset.json")).unwrap())
            .unwrap();
    assert_eq!(ds["identity"]["sensor_effects"], "scan");
    let plain_ds = std::fs::read_to_string(plain.join("dataset.json")).unwrap();
    assert!(
        !plain_ds.contains("sensor_effects"),
        "the paper's mode writes what it wrote"
    );
    let mut again = generate_cmd(s(&inputs.manifest), "multi", &base, &modelnet, &rough);
    again.extend(["--sequences", "00", "--sampling", "raycast-moving"]);
    let e = run_err(&again);
    assert!(e.contains("sensor_effects"), "{e}");
    // ... as it does the run whose objects each read as one real object (a draw of its own).
    for run in [&rough, &like_cars] {
        assert_verify_regenerates(run, &base, &modelnet, 12, &[]);
    }
}

#[test]
fn range_image_objects_stray_in_azimuth_as_the_scans_returns_do() {
    let Some(real) = real_data() else { return };
    // The real scans' firings stray from an even step by a few thousandths of a degree, ring
    // by ring the same in both scans.
    let dir = real.join("semantickitti/sequences/00");
    let jitter: Vec<lidar_ood::effects::AzimuthJitter> = ["000000", "000001"]
        .iter()
        .map(|id| {
            let p = lidar_ood::io::read_scan(&dir.join(format!("velodyne/{id}.bin"))).unwrap();
            let sensor = lidar_ood::rings::estimate(&p).unwrap();
            lidar_ood::effects::AzimuthJitter::estimate(&p, &sensor)
        })
        .collect();
    let mut sigma = jitter[0].sigma_deg.clone();
    sigma.sort_by(f64::total_cmp);
    eprintln!(
        "azimuth jitter σ (deg): min {:.4}, median {:.4}, max {:.4}",
        sigma[0],
        sigma[sigma.len() / 2],
        sigma[sigma.len() - 1]
    );
    let mut both = 0;
    for (k, (a, b)) in jitter[0]
        .sigma_deg
        .iter()
        .zip(&jitter[1].sigma_deg)
        .enumerate()
    {
        assert!((0.0005..0.02).contains(a), "ring {k}: {a}");
        if jitter[0].triples[k] > 0 && jitter[1].triples[k] > 0 {
            both += 1;
            assert!((a / b - 1.0).abs() < 0.3, "ring {k}: {a} and {b}");
        }
    }
    assert!(both >= 48, "only {both} rings read in both");
    // The range image's even columns are a shortcut the azimuth-gap rule takes; with the
    // scan's jitter it finds the objects no better than chance allows.
    let tmp = tempfile::tempdir().unwrap();
    let inputs = real_kitti(&real, tmp.path());
    let (base, modelnet) = (inputs.base.clone(), inputs.modelnet.clone());
    let rules = |effects: &str| {
        let out = tmp.path().join(effects);
        inputs.generate(&out, "range-image", effects);
        audit(&out, &base)
    };
    let (plain_rules, scan_rules) = (rules("none"), rules("scan"));
    let gap_rule = |r: &Value| find(&r["detectors"], "name", "azimuth-gap-regularity").clone();
    let (plain, jittered) = (gap_rule(&plain_rules), gap_rule(&scan_rules));
    eprintln!("azimuth-gap regularity: plain {plain}, scan {jittered}");
    assert!(plain["ap"].as_f64().unwrap() > 10.0, "{plain}");
    // `scan-objects` loses firings in the real cars' holes (runs): its gaps tell no more.
    let with_holes = gap_rule(&rules("scan-objects"));
    eprintln!("azimuth-gap regularity: scan-objects {with_holes}");
    for rule in [&jittered, &with_holes] {
        assert!(rule["ap"].as_f64().unwrap() <= 2.0, "{rule}");
        assert!(rule["auroc"].as_f64().unwrap() <= 60.0, "{rule}");
    }
    // The image's even columns fire once each; real rings fire half a step after the last for
    // about a seventh of their gaps, and with effects the objects' rings fire as theirs do.
    let half_rule = |r: &Value| find(&r["detectors"], "name", "half-step").clone();
    let (one_a_column, fired) = (half_rule(&plain_rules), half_rule(&scan_rules));
    eprintln!("half-step: plain {one_a_column}, scan {fired}");
    assert!(
        one_a_column["auroc"].as_f64().unwrap() > 60.0,
        "{one_a_column}"
    );
    assert!(fired["auroc"].as_f64().unwrap() <= 56.0, "{fired}");
    // The firings are the scan's stream's draws: verify regenerates them byte for byte.
    assert_verify_regenerates(
        &tmp.path().join("scan"),
        &base,
        &modelnet,
        4,
        &["--jobs", "2"],
    );
    // The image's rows are not the rings: the paper's objects lie between them, and a rule
    // reading the rings off the file finds them; with effects they are on the rings' beams.
    let ring_rule = |r: &Value| find(&r["detectors"], "name", "ring-residual").clone();
    let (between, on) = (ring_rule(&plain_rules), ring_rule(&scan_rules));
    eprintln!("ring-residual: plain {between}, scan {on}");
    assert!(between["ap"].as_f64().unwrap() > 20.0, "{between}");
    assert!(on["ap"].as_f64().unwrap() <= 2.0, "{on}");
    assert!(on["auroc"].as_f64().unwrap() <= 60.0, "{on}");
}

/// `raycast` casts from where the sweep started, so its objects lie off the moving sensor's
/// rings and a rule reading the rings off the file finds them (AP over 5 %, `tests/audit.rs`;
/// 16 % on docs/audit.md's 30 scans). With effects every mode puts its object points on their
/// ring's beam as the sensor saw it, off it as the ring's returns at their range lie: the
/// rule then reads them no better than the scan's own returns, in both raycast modes.
#[test]
fn raycast_objects_lie_off_the_rings_as_the_scans_returns_do_with_effects() {
    let Some(real) = real_data() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let inputs = real_kitti(&real, tmp.path());
    for mode in ["raycast", "raycast-moving"] {
        let out = tmp.path().join(mode);
        inputs.generate(&out, mode, "scan");
        let report = audit_json(&out, &[]);
        let rule = find(&report["detectors"], "name", "ring-residual");
        eprintln!("{mode} with effects: ring-residual {rule}");
        assert!(rule["ap"].as_f64().unwrap() <= 2.0, "{mode}: {rule}");
        assert!(rule["auroc"].as_f64().unwrap() <= 56.0, "{mode}: {rule}");
    }
}

/// With effects, `range-image` fires the object's cells ring by ring, each cell by the rings
/// whose returns it hides: every real return an object removed has an object point of its own
/// ring within two native steps, read from the files alone (the output unfolded into its turns
/// here, each point seen from where the sensor was, as the image is built; a lost firing's
/// return stays removed, so a few may lack one). Seen from the frame's origin, 104 of the 3,143
/// lack one: a near object's point and the far return it hides lie apart there. With a ring a cell, the
/// rings no image row fell to emitted nothing where the object hid their returns (17 % of the
/// removed returns on the README's 240 real KITTI scans).
#[test]
fn range_image_objects_return_on_every_ring_they_hide_with_effects() {
    let Some(real) = real_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = real_class_manifest(dir.path(), 1.0);
    let scans_dir = real.join("semantickitti/sequences/00/velodyne");
    let (mut removed, mut lacking) = (0usize, 0usize);
    for seed in 1..=6 {
        let out = dir.path().join(format!("ri-{seed}"));
        let seed = seed.to_string();
        let args = [
            "--sampling",
            "range-image",
            "--sensor-effects",
            "scan",
            "--seed",
            &seed,
        ];
        generate_real(&manifest, &real, "multi", &out, &args);
        for line in lidar_ood::dataset::read_insertions(&out).unwrap() {
            let (seq, id) = line.sequence_and_id();
            let base = lidar_ood::io::read_scan(&scans_dir.join(format!("{id}.bin"))).unwrap();
            let seq_dir = out.join("sequences").join(seq);
            let (points, labels) = lidar_ood::io::read_labeled_scan(
                &seq_dir.join(format!("velodyne/{id}.bin")),
                &seq_dir.join(format!("labels/{id}.label")),
            )
            .unwrap();
            let (base_turns, out_turns) = (turns_of(&base), turns_of(&points));
            assert_eq!(base_turns.last(), out_turns.last(), "{id}: turns");
            // Seen from where the sensor was, as the range image is built: the sweep's motion
            // read off the base scan's rings.
            let rings = lidar_ood::rings::estimate(&base).unwrap();
            let motion = lidar_ood::rings::sweep_motion(&base, &rings).unwrap();
            assert!(motion.explains_the_rings(), "{id}: {motion:?}");
            let az = |p: &[f32; 4]| {
                let q = motion.seen_from_sensor(p);
                (q[1] as f64).atan2(q[0] as f64).to_degrees()
            };
            let mut objects: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
            let mut kept = std::collections::BTreeSet::new();
            for (k, (p, l)) in points.iter().zip(&labels).enumerate() {
                if l.semantic() == 2 {
                    objects.entry(out_turns[k]).or_default().push(az(p));
                } else {
                    kept.insert(p.map(f32::to_bits));
                }
            }
            let step = 360.0 / 2010.0;
            for (i, p) in base.iter().enumerate() {
                if kept.contains(&p.map(f32::to_bits)) {
                    continue;
                }
                removed += 1;
                let near = objects.get(&base_turns[i]).is_some_and(|a| {
                    a.iter().any(|&b| {
                        let d = (b - az(p)).rem_euclid(360.0);
                        d.min(360.0 - d) <= 2.0 * step
                    })
                });
                lacking += usize::from(!near);
            }
        }
    }
    eprintln!("{lacking} of {removed} removed returns without an object point of their ring near");
    assert!(removed > 500, "{removed} removed");
    assert!(lacking * 200 <= removed, "{lacking} of {removed}");
}

/// A synthetic base taken by a moving sensor (0.61 m over each turn), with effects: the range
/// image is built as the sensor saw the scan, so an object hides the returns the sensor's own
/// rays would have met it on, and fires at each of them. Read from the files alone, seen from
/// where the sensor was (the motion the test gave it): every removed return has an object point
/// of its own turn at its firing, and where a ring steps from an object to the scan's returns
/// behind it (a depth edge) it steps as the ring fires, a whole or half step, not at any phase.
/// Built from the frame's origin at a random phase, 33 of 203 such edges lay under 0.4 steps and
/// 2,820 of 3,103 removed returns had no object point within 0.05 steps of their firing (now 2
/// of 158 and 117 of 3,109: returns behind a lost firing stay removed, §5b).
#[test]
fn range_image_objects_hide_and_fire_as_the_moving_sensor_did_with_effects() {
    let dir = tempfile::tempdir().unwrap();
    let modelnet = synthetic_modelnet(dir.path());
    let base = dir.path().join("moving");
    write_synthetic_base(&base, "semantickitti", 10);
    let (start, per_turn) = ([-0.3, 0.05], [0.6, -0.1]);
    for bin in walk_bins(&base) {
        move_sensor(&bin, start, per_turn);
    }
    let out = dir.path().join("ri");
    let mut a = generate_cmd("semantickitti-ood", "multi", &base, &modelnet, &out);
    a.extend(["--sampling", "range-image", "--sensor-effects", "scan"]);
    run_ok(&a);
    let fired = |p: &[f32; 4]| fired_azimuth_deg(p, start, per_turn);
    let steps = |a: f64, b: f64| ((b - a + 180.0).rem_euclid(360.0) - 180.0) / (360.0 / 2048.0);
    let (mut removed, mut unfired, mut edges, mut off_step) = (0usize, 0usize, 0usize, 0usize);
    for line in lidar_ood::dataset::read_insertions(&out).unwrap() {
        let (seq, id) = line.sequence_and_id();
        let rel = format!("sequences/{seq}/velodyne/{id}.bin");
        let base_points = lidar_ood::io::read_scan(&base.join(&rel)).unwrap();
        let (points, labels) = labelled_scan(&out, seq, id);
        let (base_turns, out_turns) = (turns_of(&base_points), turns_of(&points));
        let mut objects: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
        let mut kept = std::collections::BTreeSet::new();
        for (k, (p, l)) in points.iter().zip(&labels).enumerate() {
            match l.semantic() == 2 {
                true => objects.entry(out_turns[k]).or_default().push(fired(p)),
                false => drop(kept.insert(p.map(f32::to_bits))),
            }
        }
        for (i, p) in base_points.iter().enumerate() {
            if kept.contains(&p.map(f32::to_bits)) {
                continue;
            }
            removed += 1;
            let at_its_firing = objects
                .get(&base_turns[i])
                .is_some_and(|a| a.iter().any(|&b| steps(fired(p), b).abs() <= 0.05));
            unfired += usize::from(!at_its_firing);
        }
        let range = |p: &[f32; 4]| (p[0] as f64).hypot(p[1] as f64);
        for i in 1..points.len() {
            let object = [i - 1, i].map(|k| labels[k].semantic() == 2);
            let (a, b) = (&points[i - 1], &points[i]);
            if out_turns[i] != out_turns[i - 1]
                || object[0] == object[1]
                || (range(a) - range(b)).abs() <= 1.0
            {
                continue;
            }
            edges += 1;
            off_step += usize::from(steps(fired(a), fired(b)).abs() < 0.4);
        }
    }
    eprintln!(
        "{unfired} of {removed} removed returns not fired at; {off_step} of {edges} depth \
         edges under 0.4 steps"
    );
    assert!(
        removed > 500 && edges > 100,
        "{removed} removed, {edges} edges"
    );
    assert!(unfired * 20 <= removed, "{unfired} of {removed}");
    assert!(off_step * 50 <= edges, "{off_step} of {edges}");
}
