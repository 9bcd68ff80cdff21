//! Property tests of every reader of untrusted input (OFF and OBJ meshes, scans, labels,
//! prediction scores as text, float32 and .npy), seeded with the real files in ../shared/data/real: whatever the bytes,
//! a reader returns a value or an error naming the file; it never panics and never allocates
//! what a header merely announces. The mapped reader `score` uses agrees with the copying one.

mod common;

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use common::real_data;

/// A mutation of seed bytes: cut, flip, splice in junk, or repeat a region.
#[derive(Debug, Clone)]
enum Mutation {
    Truncate(usize),
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Duplicate(usize, usize),
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    let one = prop_oneof![
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (
            any::<usize>(),
            prop_oneof![
                proptest::collection::vec(any::<u8>(), 0..16),
                Just(b"OFF 999999999 999999999 0\n".to_vec()),
                Just(b"\r\n".to_vec()),
                Just(b" nan inf -1e308 ".to_vec()),
                Just(b"4 0 1 2 3\n3 0 0 4000000000\n".to_vec()),
            ]
        )
            .prop_map(|(i, b)| Mutation::Insert(i, b)),
        (any::<usize>(), 0usize..64).prop_map(|(i, n)| Mutation::Duplicate(i, n)),
    ];
    proptest::collection::vec(one, 1..4)
}

fn apply(seed: &[u8], ms: &[Mutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in ms {
        let at = |i: usize, b: &Vec<u8>| if b.is_empty() { 0 } else { i % (b.len() + 1) };
        match m {
            Mutation::Truncate(i) => {
                let i = at(*i, &b);
                b.truncate(i);
            }
            Mutation::Flip(i, x) => {
                if !b.is_empty() {
                    let i = i % b.len();
                    b[i] ^= x | 1;
                }
            }
            Mutation::Insert(i, junk) => {
                let i = at(*i, &b);
                b.splice(i..i, junk.iter().copied());
            }
            Mutation::Duplicate(i, n) => {
                let i = at(*i, &b);
                let end = (i + n).min(b.len());
                let part = b[i..end].to_vec();
                b.splice(i..i, part);
            }
        }
    }
    b
}

fn seeds(real: &Path, under: &str, ext: &str) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut stack = vec![real.join(under)];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(ext) {
                out.push(std::fs::read(&p).unwrap());
            }
        }
    }
    out.sort_by_key(|b| b.len());
    assert!(!out.is_empty(), "no {ext} seed files under {under}");
    out
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    })
}

/// Write `bytes` as `name` in a fresh folder and return its path.
fn as_file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// An error must name the file it is about.
fn names_file<T>(r: lidar_ood::Result<T>, p: &Path) -> bool {
    match r {
        Ok(_) => true,
        Err(e) => e.to_string().contains(&p.display().to_string()),
    }
}

#[test]
fn mesh_parsers_survive_mutated_real_meshes() {
    let Some(real) = real_data() else { return };
    // The small meshes keep each case fast; the large ones are in the real-mesh tests.
    let off: Vec<Vec<u8>> = seeds(&real, "modelnet", ".off")
        .into_iter()
        .filter(|b| b.len() < 200_000)
        .collect();
    let dir = tempfile::tempdir().unwrap();
    runner(192)
        .run(
            &(0..off.len(), mutations(), any::<bool>()),
            |(k, ms, as_obj)| {
                let bytes = apply(&off[k], &ms);
                // The OFF reader on the raw bytes, and load_mesh through both file kinds (an OFF
                // body under .obj goes through tobj and must fail cleanly, not panic).
                let _ = lidar_ood::mesh::parse_off(&bytes);
                let p = as_file(dir.path(), if as_obj { "m.obj" } else { "m.off" }, &bytes);
                prop_assert!(names_file(lidar_ood::mesh::load_mesh(&p), &p));
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn announced_counts_are_not_allocated() {
    // A 30-byte file announcing 10^12 vertices is refused before any allocation.
    let e = lidar_ood::mesh::parse_off(b"OFF\n1000000000000 1 0\n0 0 0\n").unwrap_err();
    assert!(e.contains("more than a"), "{e}");
    let e = lidar_ood::mesh::parse_off(b"OFF18446744073709551615 18446744073709551615 0\n")
        .unwrap_err();
    assert!(e.contains("more than a"), "{e}");
}

/// The scores as `np.save` writes a float32 array (format 1.0).
fn npy_f32(v: &[f32]) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({},), }}",
        v.len()
    );
    let pad = (64 - (10 + dict.len() + 1) % 64) % 64;
    let header = format!("{dict}{}\n", " ".repeat(pad));
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    out
}

#[test]
fn npy_score_reader_survives_mutated_arrays() {
    let Some(real) = real_data() else { return };
    let scan = std::fs::read(real.join("semantickitti/sequences/00/velodyne/000000.bin")).unwrap();
    // The real intensities of 3000 points as float32 scores, saved as .npy.
    let scores: Vec<f32> = scan[..16 * 3000]
        .chunks_exact(16)
        .map(|p| f32::from_le_bytes(p[12..16].try_into().unwrap()))
        .collect();
    let seed = npy_f32(&scores);
    let dir = tempfile::tempdir().unwrap();
    runner(256)
        .run(&mutations(), |ms| {
            let p = as_file(dir.path(), "s.npy", &apply(&seed, &ms));
            let r = lidar_ood::score::predictions::read_scores(&p, 3000);
            if let Ok(v) = &r {
                prop_assert_eq!(v.len(), 3000);
                prop_assert!(v.iter().all(|x| x.is_finite()));
            }
            prop_assert!(names_file(r, &p));
            Ok(())
        })
        .unwrap();
    // A header announcing far more data than the file holds is refused before any allocation.
    let mut huge = seed.clone();
    let at = huge.windows(7).position(|w| w == b"(3000,)").unwrap();
    huge.splice(at..at + 7, b"(999999999999,)".iter().copied());
    let p = as_file(dir.path(), "huge.npy", &huge);
    let e = lidar_ood::score::predictions::read_scores(&p, 3000)
        .unwrap_err()
        .to_string();
    assert!(e.contains("truncated"), "{e}");
}

#[test]
fn scan_label_and_score_readers_survive_mutated_real_files() {
    let Some(real) = real_data() else { return };
    let scan = std::fs::read(real.join("semantickitti/sequences/00/velodyne/000000.bin")).unwrap();
    let labels =
        std::fs::read(real.join("semantickitti/sequences/00/labels/000000.label")).unwrap();
    // Seeds cut to a few thousand points: mutations then hit headers, tails and sizes.
    let (scan, labels) = (&scan[..16 * 3000], &labels[..4 * 3000]);
    let scores: String = scan
        .chunks_exact(16)
        .map(|p| format!("{:.6}\n", f32::from_le_bytes(p[12..16].try_into().unwrap())))
        .collect();
    let dir = tempfile::tempdir().unwrap();
    runner(160)
        .run(&(mutations(), mutations(), mutations()), |(ms, ml, mt)| {
            let (b, l, t) = (
                apply(scan, &ms),
                apply(labels, &ml),
                apply(scores.as_bytes(), &mt),
            );
            let (pb, pl) = (
                as_file(dir.path(), "s.bin", &b),
                as_file(dir.path(), "s.label", &l),
            );
            let pt = as_file(dir.path(), "s.txt", &t);
            let pf = as_file(dir.path(), "f.bin", &b);
            prop_assert!(names_file(lidar_ood::io::read_scan(&pb), &pb));
            prop_assert!(names_file(lidar_ood::io::read_labels(&pl), &pl));
            let both = lidar_ood::io::read_labeled_scan(&pb, &pl);
            if let Ok((p, l)) = &both {
                prop_assert_eq!(p.len(), l.len());
                prop_assert!(p.iter().all(|q| q.iter().all(|v| v.is_finite())));
            }
            // `score` maps the files instead: the same points, or the same error.
            match (&both, lidar_ood::io::map_labeled_scan(&pb, &pl)) {
                (Ok((p, l)), Ok((mp, ml))) => {
                    prop_assert_eq!(&p[..], &mp[..]);
                    prop_assert_eq!(&l[..], &ml[..]);
                }
                (Err(a), Err(b)) => prop_assert_eq!(a.to_string(), b.to_string()),
                (a, b) => prop_assert!(false, "read {:?}, mapped {:?}", a.is_ok(), b.is_ok()),
            }
            prop_assert!(names_file(
                lidar_ood::score::predictions::read_scores(&pt, 3000),
                &pt
            ));
            prop_assert!(names_file(
                lidar_ood::score::predictions::read_scores(&pf, 12_000),
                &pf
            ));
            Ok(())
        })
        .unwrap();
}

/// Text scores read line by line with the standard library's parser, as the format promises:
/// blank lines skipped, ASCII whitespace around a value ignored, each value parsed as float64
/// and rounded once to float32; the first line that holds no number finite as float32 is the
/// error.
fn scores_line_by_line(text: &[u8]) -> Result<Vec<f32>, usize> {
    let mut v = Vec::new();
    for (no, line) in text.split(|&b| b == b'\n').enumerate() {
        let t = line.trim_ascii();
        if t.is_empty() {
            continue;
        }
        let x: f64 = std::str::from_utf8(t)
            .ok()
            .and_then(|s| s.parse().ok())
            // Finite as the float32 it is read as (1e39 is not).
            .filter(|x: &f64| (*x as f32).is_finite())
            .ok_or(no + 1)?;
        v.push(x as f32);
    }
    Ok(v)
}

#[test]
fn text_scores_read_in_place_as_line_by_line() {
    let Some(real) = real_data() else { return };
    let scan = std::fs::read(real.join("semantickitti/sequences/00/velodyne/000000.bin")).unwrap();
    // The ways methods write scores: shortest round trip, fixed, np.savetxt's %.18e, CRLF,
    // padded, with blank lines.
    let text: String = (scan[..16 * 2000].chunks_exact(16).enumerate())
        .map(|(k, p)| {
            let v = f32::from_le_bytes(p[12..16].try_into().unwrap()) - 0.3;
            match k % 6 {
                0 => format!("{v}\n"),
                1 => format!("{v:.6}\n"),
                2 => format!("{:.18e}\n", v as f64),
                3 => format!("{v}\r\n"),
                4 => format!("  {v:e}\t\n"),
                _ => format!("{v}\n\n"),
            }
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    runner(300)
        .run(&mutations(), |ms| {
            let t = apply(text.as_bytes(), &ms);
            let pt = as_file(dir.path(), "s.txt", &t);
            match scores_line_by_line(&t) {
                Ok(v) => {
                    let got = lidar_ood::score::predictions::read_scores(&pt, v.len());
                    let got = got.map_err(|e| e.to_string());
                    prop_assert!(got.is_ok(), "{:?}", got);
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    prop_assert_eq!(bits(&got.unwrap()), bits(&v));
                }
                Err(line) => {
                    let e = lidar_ood::score::predictions::read_scores(&pt, 0).unwrap_err();
                    let e = e.to_string();
                    prop_assert!(e.contains(&format!("line {line}:")), "line {}: {}", line, e);
                    prop_assert!(e.contains("s.txt"), "{}", e);
                }
            }
            Ok(())
        })
        .unwrap();
}
