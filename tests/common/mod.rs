#![allow(dead_code)]
//! Shared helpers for the integration tests.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use lidar_ood::dataset::{read_insertions, InsertionLine};
use lidar_ood::generate::place::Footprint;
use lidar_ood::generate::project::Projection;
use lidar_ood::generate::record::ObjectRecord;
use lidar_ood::io::{read_labeled_scan, Label};
use lidar_ood::manifest::Manifest;

mod real_base;
#[allow(unused_imports)] // not every test binary takes it
pub use real_base::cycled_real_base;

/// `../shared/data/real` beside the checkout. Missing data skips a test, except under
/// LIDAR_OOD_REQUIRE_REAL_DATA=1 (CI), where it fails it.
pub fn real_data() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real");
    if p.join("SOURCES.md").exists() {
        return Some(p);
    }
    if std::env::var("LIDAR_OOD_REQUIRE_REAL_DATA").as_deref() == Ok("1") {
        panic!(
            "real sample data missing at {} and LIDAR_OOD_REQUIRE_REAL_DATA=1",
            p.display()
        );
    }
    eprintln!("skipping: no real sample data at {}", p.display());
    None
}

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lidar-ood"))
}

pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("binary runs")
}

pub fn run_ok(args: &[&str]) -> String {
    let o = run(args);
    assert!(
        o.status.success(),
        "lidar-ood {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Run expecting failure; returns stderr.
pub fn run_err(args: &[&str]) -> String {
    let o = run(args);
    assert!(
        !o.status.success(),
        "lidar-ood {args:?} unexpectedly succeeded"
    );
    String::from_utf8(o.stderr).unwrap()
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `generate --manifest M --split SPLIT --base B --modelnet MN --out O`, for more arguments
/// to follow.
pub fn generate_cmd<'a>(
    manifest: &'a str,
    split: &'a str,
    base: &'a Path,
    modelnet: &'a Path,
    out: &'a Path,
) -> Vec<&'a str> {
    vec![
        "generate",
        "--manifest",
        manifest,
        "--split",
        split,
        "--base",
        s(base),
        "--modelnet",
        s(modelnet),
        "--out",
        s(out),
    ]
}

/// A manifest drawing only the 7 classes the real ModelNet sample covers (`fraction` of the
/// scans anomalous), written in `dir`.
pub fn real_class_manifest(dir: &Path, fraction: f64) -> PathBuf {
    real_class_manifest_for(dir, "semantickitti-ood", fraction)
}

/// [`real_class_manifest`] for any built-in manifest: its class and reflectivity tables whole,
/// the classes drawn only those of the real ModelNet sample (`draw_classes`), so ρ̄ is the 29
/// classes' as on a full ModelNet40 (§5).
pub fn real_class_manifest_for(dir: &Path, builtin: &str, fraction: f64) -> PathBuf {
    let keep = [
        "bathtub",
        "bed",
        "chair",
        "stool",
        "flower_pot",
        "lamp",
        "toilet",
    ];
    let drawn: Vec<String> = keep.iter().map(|c| format!("\"{c}\"")).collect();
    let m = lidar_ood::manifest::builtin(&format!("{builtin}.toml"))
        .unwrap()
        .replace(
            "\n[base]",
            &format!("\ndraw_classes = [{}]\n\n[base]", drawn.join(", ")),
        )
        .replace(
            "anomalous_fraction = 0.4",
            &format!("anomalous_fraction = {fraction}"),
        )
        .replace(
            "anomalous_fraction = 0.6",
            &format!("anomalous_fraction = {fraction}"),
        );
    let p = dir.join(format!("real-{builtin}.toml"));
    std::fs::write(&p, m).unwrap();
    p
}

/// `generate` of the multi split of sequence `seq` in sampling `mode` with sensor `effects`;
/// returns the summary line.
pub fn generate_multi(
    manifest: &Path,
    base: &Path,
    modelnet: &Path,
    out: &Path,
    seq: &str,
    mode: &str,
    effects: &str,
) -> String {
    let mut a = generate_cmd(s(manifest), "multi", base, modelnet, out);
    a.extend([
        "--sequences",
        seq,
        "--sampling",
        mode,
        "--sensor-effects",
        effects,
    ]);
    run_ok(&a)
}

/// The inputs of the tests that audit real KITTI scans: the two labelled real scans cycled to
/// 12 of sequence 00, a manifest from [`real_class_manifest`] (every scan anomalous) and the
/// real ModelNet sample, all but the sample in `dir`.
pub struct RealKitti {
    pub base: PathBuf,
    pub manifest: PathBuf,
    pub modelnet: PathBuf,
}

pub fn real_kitti(real: &Path, dir: &Path) -> RealKitti {
    RealKitti {
        base: cycled_real_base(real, dir, "00", 12).unwrap(),
        manifest: real_class_manifest(dir, 1.0),
        modelnet: real.join("modelnet"),
    }
}

impl RealKitti {
    /// [`generate_multi`] of its scans into `out`.
    pub fn generate(&self, out: &Path, mode: &str, effects: &str) -> String {
        let (m, b, mn) = (&self.manifest, &self.base, &self.modelnet);
        generate_multi(m, b, mn, out, "00", mode, effects)
    }
}

/// `generate` on the two labelled real KITTI scans (sequence 00) with a manifest from
/// [`real_class_manifest`]; returns the summary line.
pub fn generate_real(
    manifest: &Path,
    real: &Path,
    split: &str,
    out: &Path,
    extra: &[&str],
) -> String {
    let (base, modelnet) = (real.join("semantickitti"), real.join("modelnet"));
    let mut args = generate_cmd(s(manifest), split, &base, &modelnet, out);
    args.extend(["--sequences", "00", "--limit", "2"]);
    args.extend_from_slice(extra);
    run_ok(&args)
}

/// `lidar-ood audit --dataset DATASET --json ...` with `extra` arguments, its report parsed.
/// `verify` with the inputs re-generates `scans` scans of `dataset` to the same bytes (its
/// `--sample`; `extra` options after), and says so.
pub fn assert_verify_regenerates(
    dataset: &Path,
    base: &Path,
    modelnet: &Path,
    scans: usize,
    extra: &[&str],
) {
    let sample = scans.to_string();
    let mut args = vec!["verify", "--dataset", s(dataset), "--base", s(base)];
    args.extend(["--modelnet", s(modelnet), "--sample", &sample]);
    args.extend(extra);
    let v = run_ok(&args);
    assert!(v.contains(&format!("{scans} scans re-generated")), "{v}");
}

pub fn audit_json(dataset: &Path, extra: &[&str]) -> serde_json::Value {
    let json = dataset.with_extension("audit.json");
    let mut a = vec!["audit", "--dataset", s(dataset), "--json", s(&json)];
    a.extend_from_slice(extra);
    let out = run_ok(&a);
    assert!(out.contains("intensity-rarity"), "{out}");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

/// The points and labels of scan `id` of sequence `seq` in the SemanticKITTI-layout folder
/// `root` (a base or an output).
pub fn labelled_scan(root: &Path, seq: &str, id: &str) -> (Vec<lidar_ood::io::Point>, Vec<Label>) {
    let d = root.join("sequences").join(seq);
    read_labeled_scan(
        &d.join(format!("velodyne/{id}.bin")),
        &d.join(format!("labels/{id}.label")),
    )
    .unwrap()
}

pub fn read_f32x4(p: &Path) -> Vec<[f32; 4]> {
    lidar_ood::io::read_scan(p).unwrap()
}

/// Check every protocol invariant of one generated scan against its base scan.
pub fn check_scan(
    m: &Manifest,
    split: &str,
    base: (&Path, &Path),
    out: (&Path, &Path),
    line: &InsertionLine,
) -> usize {
    let (bp, bl) = read_labeled_scan(base.0, base.1).unwrap();
    let (op, ol) = read_labeled_scan(out.0, out.1).unwrap();
    let anomaly = m.file.anomaly_label;
    let proj = Projection::new(&m.file.sensor);
    let objects = &line.objects;
    let n_obj: usize = objects.iter().map(|o| o.points).sum();
    assert_eq!(op.len(), line.points, "recorded point count");
    assert_eq!(bp.len(), line.base_points, "recorded base point count");
    // Object points stand among the scan's, where the sensor would have written them; each
    // object's points in the file's order.
    let is_object: Vec<bool> = ol.iter().map(|l| l.semantic() == anomaly).collect();
    assert_eq!(is_object.iter().filter(|&&o| o).count(), n_obj);
    let kept: Vec<([f32; 4], Label)> = (op.iter().zip(&ol).zip(&is_object))
        .filter(|(_, &o)| !o)
        .map(|((p, l), _)| (*p, *l))
        .collect();
    let by_instance = |inst: u16| -> Vec<([f32; 4], Label)> {
        (op.iter().zip(&ol))
            .filter(|(_, l)| l.semantic() == anomaly && l.instance() == inst)
            .map(|(p, l)| (*p, *l))
            .collect()
    };
    // Surviving scan points: the base points in order, byte for byte, with their labels.
    let mut removed = vec![true; bp.len()];
    let mut j = 0;
    for (p, l) in kept.iter().map(|(p, l)| (p, l)) {
        while j < bp.len() && (bp[j].map(f32::to_bits) != p.map(f32::to_bits) || bl[j] != *l) {
            j += 1;
        }
        assert!(
            j < bp.len(),
            "output point {p:?} is not a base point in order"
        );
        removed[j] = false;
        j += 1;
    }
    let firing = stored_firing_by_firing(&bp, m.file.sensor.beams);
    // Fresh instance ids, one per object, above every base instance.
    let max_inst = bl.iter().map(|l| l.instance()).max().unwrap_or(0);
    let mut object_cells: BTreeMap<usize, f64> = BTreeMap::new();
    let (imin, imax) = bp
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
            (a.min(p[3]), b.max(p[3]))
        });
    let mut seen_inst = BTreeSet::new();
    for o in objects {
        let n = o.points;
        assert!(
            n >= m.file.placement.min_visible_points,
            "object of {n} points: fewer than min_visible_points"
        );
        let inst = o.instance;
        assert!(inst > max_inst && seen_inst.insert(inst));
        let class = m.classes.get(&o.class).expect("a table class");
        let size = o.size_m;
        assert!(
            size >= class.size_m[0] && size <= class.size_m[1],
            "{} size {size}",
            class.name
        );
        let points = by_instance(inst);
        assert_eq!(points.len(), n, "object {inst}: recorded point count");
        for &(p, l) in &points {
            assert_eq!(l, Label::new(anomaly, inst));
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            assert!(
                x.hypot(y) <= m.file.placement.radius_m,
                "object point beyond the radius"
            );
            assert!(
                p[3] >= imin.max(0.0) && p[3] <= imax,
                "intensity {} outside the scan's {imin}..{imax}",
                p[3]
            );
            let (cell, r) = proj.cell(x, y, z);
            if firing {
                // Checked slot by slot below; several firings may share a cell.
                let nearest = object_cells.entry(cell).or_insert(r);
                *nearest = nearest.min(r);
                continue;
            }
            // On the beam of its cell: re-projecting the cell at the point's range gives the point.
            let q = proj.reproject(cell, r);
            assert!(
                (q[0] - x).abs() + (q[1] - y).abs() + (q[2] - z).abs() < 1e-5 * r.max(1.0),
                "off-beam point {p:?}"
            );
            assert!(
                object_cells.insert(cell, r).is_none(),
                "two object points in one cell"
            );
        }
        // Stands on allowed surface, clear of everything else.
        let fp = footprint(o);
        let g = o.ground;
        let surfaces = &m.split(split).unwrap().surfaces;
        let allowed_learning: Vec<usize> = surfaces.iter().map(|&s| m.labels.learning(s)).collect();
        // Support: the plane it stands on fits at least min_support_points allowed-surface
        // points within the footprint's circumradius + support margin, it is no steeper than
        // the limit, and the object's lowest point (z of the pose) lies on it.
        let rules = &m.file.placement;
        let support_r = fp.hx.hypot(fp.hy) + rules.support_margin_m;
        let mut support = 0;
        for (p, l) in bp.iter().zip(&bl) {
            let (dx, dy) = (p[0] as f64 - fp.cx, p[1] as f64 - fp.cy);
            let allowed = surfaces.contains(&l.semantic())
                || allowed_learning.contains(&m.labels.learning(l.semantic()));
            if allowed && dx.hypot(dy) <= support_r {
                support += 1;
            }
        }
        assert!(
            support >= rules.min_support_points,
            "{} stands on {support} allowed-surface points, fewer than {}",
            o.class,
            rules.min_support_points
        );
        assert!(
            g[0].hypot(g[1]).atan().to_degrees() <= rules.max_slope_deg + 1e-9,
            "ground plane steeper than the limit"
        );
        assert!(
            (o.pose.z - (g[0] * fp.cx + g[1] * fp.cy + g[2])).abs() < 1e-9,
            "the object does not stand on its ground plane"
        );
        for (p, l) in bp.iter().zip(&bl) {
            let (lx, ly) = fp.local(p[0] as f64, p[1] as f64);
            if lx.abs() > fp.hx || ly.abs() > fp.hy {
                continue;
            }
            let h = p[2] as f64 - (g[0] * p[0] as f64 + g[1] * p[1] as f64 + g[2]);
            if h >= -0.1 && h <= fp.height {
                let ok = surfaces.contains(&l.semantic())
                    || allowed_learning.contains(&m.labels.learning(l.semantic()));
                assert!(
                    ok,
                    "scan point of class {} inside the object's box",
                    l.semantic()
                );
            }
        }
    }
    for (a, oa) in objects.iter().enumerate() {
        for ob in &objects[a + 1..] {
            assert!(
                !footprint(oa).overlaps(&footprint(ob), 0.0),
                "object footprints overlap"
            );
        }
    }
    if firing {
        // A sweep stored firing by firing keeps its length: each object point is in the slot
        // of the firing it hides, on that firing's beam and nearer than its return; every other slot is the base's, byte for byte; and no return is
        // kept in a cell an object point is in (the object won it: all its returns are behind).
        assert_eq!(op.len(), bp.len(), "a firing-order sweep keeps its length");
        for i in 0..bp.len() {
            let (o, b) = (&op[i], &bp[i]);
            if !is_object[i] {
                assert_eq!(o.map(f32::to_bits), b.map(f32::to_bits), "slot {i} changed");
                assert_eq!(ol[i], bl[i], "slot {i}'s label changed");
                continue;
            }
            let norm = |p: &[f32; 4]| {
                let v = [p[0] as f64, p[1] as f64, p[2] as f64];
                let r = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                (v, r)
            };
            let ((ov, or), (bv, br)) = (norm(o), norm(b));
            if br < 1e-2 {
                continue; // a no-return slot the object took
            }
            // On a line from the sensor through the return: the object point lies between
            // the return and where that line passes the sensor's axis, within 0.6 m of it
            // (the sensor moves up to half a metre over a sweep; its lasers sit a few cm up).
            assert!(
                or <= br + 1e-4,
                "slot {i}: object at {or} m behind the return at {br}"
            );
            let (dx, dy, dz) = (ov[0] - bv[0], ov[1] - bv[1], ov[2] - bv[2]);
            let run = dx * dx + dy * dy;
            if run > 1e-4 {
                let s = -(bv[0] * dx + bv[1] * dy) / run;
                let miss = (bv[0] * dy - bv[1] * dx).abs() / run.sqrt();
                let z = bv[2] + s * dz;
                assert!(
                    s >= 1.0 - 1e-6 && miss < 0.6 && z.abs() < 0.6,
                    "slot {i}: the object point is not on a beam through the return \
                     (passes the axis {miss} m off at z {z}, s {s})"
                );
            }
        }
        let hidden_cells: BTreeSet<usize> = (bp.iter().zip(&removed))
            .filter(|(p, &r)| r && p[0].hypot(p[1]).hypot(p[2]) > 1e-2)
            .map(|(p, _)| proj.cell_of_point(p).0)
            .collect();
        for (k, p) in bp.iter().enumerate() {
            let (cell, r) = proj.cell_of_point(p);
            if !removed[k] && r > 1e-2 {
                assert!(
                    !hidden_cells.contains(&cell),
                    "return {k} kept in a cell whose other returns an object hid"
                );
            }
        }
        return objects.len();
    }
    // Occlusion: a base point is removed exactly when an object won its cell, and then it
    // lies behind the object point.
    for (k, p) in bp.iter().enumerate() {
        let (cell, r) = proj.cell_of_point(p);
        match object_cells.get(&cell) {
            Some(&obj_r) => {
                assert!(removed[k], "scan point kept in an object-won cell");
                assert!(
                    r + 1e-4 >= obj_r,
                    "removed scan point at {r} was in front of the object at {obj_r}"
                );
            }
            None => assert!(!removed[k], "scan point removed outside the object's cells"),
        }
    }
    objects.len()
}

/// Whether a scan is stored firing by firing, `beams` points a firing (nuScenes), by this
/// test's own reading: the elevation of a point `beams` slots on is about its own, the next
/// point's is not.
pub fn stored_firing_by_firing(points: &[[f32; 4]], beams: usize) -> bool {
    if beams == 0 || !points.len().is_multiple_of(beams) {
        return false;
    }
    let el = |p: &[f32; 4]| {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        ((x * x + y * y).sqrt() > 2.5).then(|| z.atan2(x.hypot(y)).to_degrees())
    };
    let median_step = |lag: usize| {
        let mut d: Vec<f64> = (0..points.len() - lag)
            .filter_map(|i| Some((el(&points[i])? - el(&points[i + lag])?).abs()))
            .collect();
        d.sort_by(f64::total_cmp);
        d.get(d.len() / 2).copied().unwrap_or(f64::NAN)
    };
    // ... and a point's next neighbour is on another laser (ring by ring, it is on its own).
    median_step(beams) < 0.1 && median_step(1) > 0.5
}

/// The footprint an object record describes.
pub fn footprint(o: &ObjectRecord) -> Footprint {
    Footprint {
        cx: o.pose.x,
        cy: o.pose.y,
        yaw: o.pose.yaw,
        hx: o.half_extent_m[0],
        hy: o.half_extent_m[1],
        height: o.height_m,
    }
}

pub fn check_dataset(m: &Manifest, split: &str, base_root: &Path, out: &Path) -> usize {
    let lines = read_insertions(out).unwrap();
    let mut total = 0;
    for line in &lines {
        let (seq, id) = line.sequence_and_id();
        let b = base_root.join("sequences").join(seq);
        let b = if b.is_dir() { b } else { base_root.join(seq) }; // scene folders
        let o = out.join("sequences").join(seq);
        total += check_scan(
            m,
            split,
            (
                &b.join(format!("velodyne/{id}.bin")),
                &b.join(format!("labels/{id}.label")),
            ),
            (
                &o.join(format!("velodyne/{id}.bin")),
                &o.join(format!("labels/{id}.label")),
            ),
            line,
        );
    }
    total
}

/// A synthetic SemanticKITTI-like base set of `scans` scans and a procedural ModelNet tree with
/// two models per class, under `root`.
pub fn synthetic_inputs(root: &Path, scans: usize) -> (PathBuf, PathBuf) {
    let base = root.join("base");
    write_synthetic_base(&base, "semantickitti", scans);
    (base, synthetic_modelnet(root))
}

/// `scans` synthetic scans of the built-in `sensor` profile, in its layout, at `base`.
pub fn write_synthetic_base(base: &Path, sensor: &str, scans: usize) {
    let profile = lidar_ood::synth::SensorProfile::builtin(sensor).unwrap();
    lidar_ood::synth::write_base_dataset(base, &profile, scans, 11).unwrap();
}

/// The procedural ModelNet tree (two models per class of the built-in table) at `root/modelnet`.
pub fn synthetic_modelnet(root: &Path) -> PathBuf {
    let classes: Vec<String> = lidar_ood::manifest::ClassTable::builtin()
        .classes
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let modelnet = root.join("modelnet");
    lidar_ood::synth::meshes::write_modelnet_tree(&modelnet, &classes, 2).unwrap();
    modelnet
}

/// A built-in manifest with one text replaced, written as `dir/name` (its tables are the
/// built-in ones).
pub fn builtin_manifest_with(
    dir: &Path,
    builtin: &str,
    from: &str,
    to: &str,
    name: &str,
) -> PathBuf {
    let text = lidar_ood::manifest::builtin(&format!("{builtin}.toml")).unwrap();
    assert!(text.contains(from), "{builtin} has no {from:?}");
    let p = dir.join(name);
    std::fs::write(&p, text.replace(from, to)).unwrap();
    p
}

/// `sums` against `golden/<name>`: a change to the output bytes must be deliberate
/// (LIDAR_OOD_BLESS=1 rewrites the file).
pub fn assert_golden(name: &str, sums: &str) {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("golden")
        .join(name);
    if std::env::var("LIDAR_OOD_BLESS").as_deref() == Ok("1") {
        std::fs::write(&golden, sums).unwrap();
    }
    assert_eq!(
        sums,
        std::fs::read_to_string(&golden).expect("golden file present"),
        "output differs from golden/{name}"
    );
}

/// Every file below `dir` (relative path -> bytes), to prove a folder was not touched.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

/// `points` as a sensor moving from `start` by `per_turn` (m, horizontally) over its turn,
/// the turn starting at the back, would have stored them: each point seen from where the
/// sensor was at its firing, in one frame (the points' order kept).
pub fn moved_sensor(points: &[[f32; 4]], start: [f64; 2], per_turn: [f64; 2]) -> Vec<[f32; 4]> {
    points
        .iter()
        .map(|p| {
            // The portable atan2 (§7): the moved scans feed a golden file.
            let a = lidar_ood::math::atan2(p[1] as f64, p[0] as f64).to_degrees();
            let t = (a + 180.0).rem_euclid(360.0) / 360.0;
            let o = [start[0] + t * per_turn[0], start[1] + t * per_turn[1]];
            [p[0] + o[0] as f32, p[1] + o[1] as f32, p[2], p[3]]
        })
        .collect()
}

/// Rewrite a scan as a sensor moving `per_turn` (m) over its turn from the back would have
/// stored it: each point seen from where the sensor was at its firing, in one frame (the
/// points' order, and so their rings, kept).
pub fn move_sensor(bin: &Path, start: [f64; 2], per_turn: [f64; 2]) {
    let moved = moved_sensor(&lidar_ood::io::read_scan(bin).unwrap(), start, per_turn);
    lidar_ood::io::write_scan(bin, &moved).unwrap();
}

/// The `.bin` files below `dir`, sorted.
pub fn walk_bins(dir: &Path) -> Vec<PathBuf> {
    (snapshot(dir).into_keys())
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .map(|p| dir.join(p))
        .collect()
}

/// The azimuth (degrees) the sensor of `moved_sensor` fired at to return `p`: seen from where
/// it was at that firing, by fixed-point steps from the point's own azimuth (worked out here
/// from the motion a test gave it, not from the generator's fit).
pub fn fired_azimuth_deg(p: &[f32; 4], start: [f64; 2], per_turn: [f64; 2]) -> f64 {
    let (x, y) = (p[0] as f64, p[1] as f64);
    let mut a = y.atan2(x);
    for _ in 0..4 {
        let t = (a.to_degrees() + 180.0).rem_euclid(360.0) / 360.0;
        a = (y - start[1] - t * per_turn[1]).atan2(x - start[0] - t * per_turn[0]);
    }
    a.to_degrees()
}

/// Turns of a scan stored ring by ring (KITTI), unfolded here without the generator's code: a
/// point starts a new turn where its azimuth, counter-clockwise in [0°, 360°), falls back by
/// more than 20° from the point before. Each point's turn.
pub fn turns_of(points: &[[f32; 4]]) -> Vec<usize> {
    let az = |p: &[f32; 4]| {
        (p[1] as f64)
            .atan2(p[0] as f64)
            .to_degrees()
            .rem_euclid(360.0)
    };
    let mut turn = 0;
    let mut out = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        if i > 0 && az(p) < az(&points[i - 1]) - 20.0 {
            turn += 1;
        }
        out.push(turn);
    }
    out
}
