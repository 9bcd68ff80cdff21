//! The output folder of a run, as one room: who claimed it for which run, the records of the
//! scans finished in it, the temporaries of the processes writing into it, and the dataset
//! files that close it (§6 "Run identity", "Resume and shards").
//!
//! Any number of processes may work in one folder at once, as a cluster's array tasks do
//! (they start within the same second): the shards of a run, or the same run twice.
//!
//! - **Claim.** The first process prepares `.lidar-ood/` (with `run.json`, the run identity)
//!   under a temporary name and renames it into place: a directory rename is atomic, and fails
//!   when another process's is already there. So the identity exists before anything else
//!   does; every other process finds it and joins (the same identity) or is refused (another,
//!   with the differences named), and a folder with other files in it and no identity is
//!   refused whatever the timing (they are looked at again after the identity is).
//! - **Scans.** A scan is finished when its record exists (written last, atomically, after
//!   its outputs). Two processes doing the same scan write the same bytes, each through its
//!   own temporary and a rename, so either may win and nothing is ever half-written.
//! - **Temporaries** carry their writer's host and pid (`io::atomic`). Only a dead writer's
//!   are removed: on this host one whose pid is gone, on another one untouched for
//!   `STALE_AFTER`.
//! - **Finalization.** The dataset files (`insertions.jsonl`, `dataset.json`, `SHA256SUMS`)
//!   are written by whichever process sees every scan finished, under `.lidar-ood/finalize.lock`
//!   (created exclusively; a dead holder's lock is taken over), and only where they differ
//!   from what is on disk: a run finalized once is not written again.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use crate::dataset::{RunIdentity, DATASET_JSON, INSERTIONS, SHA256SUMS, STATE_DIR};
use crate::error::{Error, Result};
use crate::io::{host_name, temporary_writer, write_atomic_bytes, writer_tag};
use crate::io::{TEMP_PREFIX, TEMP_SUFFIX};
use crate::layout::ScanRef;

use super::record::ScanRecord;

/// What generate writes into an output folder; `--force` removes exactly these.
const OUTPUTS: [&str; 5] = [STATE_DIR, "sequences", DATASET_JSON, INSERTIONS, SHA256SUMS];
/// A temporary or lock of another host untouched this long is a dead process's: a scan's
/// files take well under a second to write.
const STALE_AFTER: Duration = Duration::from_secs(15 * 60);
const FINALIZE_LOCK: &str = "finalize.lock";

/// A claimed output folder.
pub struct RunFolder {
    out: PathBuf,
}

/// How finalization went for this process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finalization {
    /// This process wrote the dataset files (`changed`: false when they were already right).
    Done { changed: bool },
    /// Another live process is finalizing (its host.pid).
    ByOther(String),
}

impl RunFolder {
    /// Make `out` this run's folder, or join it if it already is. A folder another run made is
    /// refused, naming what differs, without touching it (`force` starts it over); a folder
    /// holding anything but a run's files is always refused.
    pub fn claim(out: &Path, identity: &RunIdentity, force: bool) -> Result<Self> {
        if out.exists() && !out.is_dir() {
            // The system's own word for it is "File exists" (os error 17).
            return Err(Error::invalid(
                out,
                "not a folder: the output is a dataset folder (a new one, or one a run made)",
            ));
        }
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let folder = RunFolder {
            out: out.to_path_buf(),
        };
        let mut forced = false;
        for _ in 0..4 {
            match RunIdentity::read(out)? {
                Some(r) if r == *identity => return Ok(folder),
                Some(r) if !force || forced => {
                    let another_build = r.source_sha256 != identity.source_sha256;
                    return Err(Error::invalid(
                        out,
                        format!(
                            "this folder holds another run ({}); nothing was touched. {}",
                            r.differences(identity).join("; "),
                            if another_build {
                                "It was begun by another build of lidar-ood, whose scans may \
                                 differ: finish it with that build, use another --out, or \
                                 --force to start the folder over"
                            } else {
                                "Use another --out, the same options, or --force to start the \
                                 folder over"
                            }
                        ),
                    ));
                }
                Some(_) => {
                    folder.remove_outputs()?;
                    forced = true;
                }
                None if !forced => {
                    if let Some(name) = folder.foreign_entry()? {
                        // Made by a process that claimed it since the identity was read?
                        if RunIdentity::read(out)?.is_some() {
                            continue;
                        }
                        return Err(Error::invalid(
                            out,
                            format!(
                                "not empty and not made by lidar-ood generate (it holds {name:?}, \
                                 and no {STATE_DIR}/run.json); nothing was touched. Choose an \
                                 empty or new --out"
                            ),
                        ));
                    }
                }
                None => {}
            }
            if folder.rename_claim_into_place(identity)? {
                return Ok(folder);
            }
            // Another process's claim got there first: read it.
        }
        Err(Error::invalid(
            out,
            format!(
                "{STATE_DIR} is there but holds no run.json: a damaged folder; nothing was touched"
            ),
        ))
    }

    /// The first entry of the folder that is not a temporary (and not `.lidar-ood`, whose
    /// run.json is read separately).
    fn foreign_entry(&self) -> Result<Option<String>> {
        let entries = std::fs::read_dir(&self.out).map_err(|e| Error::io(&self.out, e))?;
        for e in entries {
            let name = e.map_err(|e| Error::io(&self.out, e))?.file_name();
            let name = name.to_string_lossy().into_owned();
            let temporary = name.starts_with(TEMP_PREFIX) && name.ends_with(TEMP_SUFFIX);
            if !temporary && name != STATE_DIR {
                return Ok(Some(name));
            }
        }
        Ok(None)
    }

    /// Prepare `.lidar-ood/run.json` under a temporary name and rename it into place; false
    /// if another process's claim is there already.
    fn rename_claim_into_place(&self, identity: &RunIdentity) -> Result<bool> {
        let staged = self.out.join(format!(
            "{TEMP_PREFIX}{}.claim{}{TEMP_SUFFIX}",
            writer_tag(),
            unique()
        ));
        let _ = std::fs::remove_dir_all(&staged);
        std::fs::create_dir(&staged).map_err(|e| Error::io(&staged, e))?;
        write_atomic_bytes(&staged.join("run.json"), identity.to_json().as_bytes())?;
        let target = self.out.join(STATE_DIR);
        match std::fs::rename(&staged, &target) {
            Ok(()) => Ok(true),
            Err(e) => {
                let _ = std::fs::remove_dir_all(&staged);
                if target.exists() {
                    Ok(false)
                } else {
                    Err(Error::io(&target, e))
                }
            }
        }
    }

    fn remove_outputs(&self) -> Result<()> {
        for name in OUTPUTS {
            let p = self.out.join(name);
            let gone = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            match gone {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(&p, e)),
                _ => {}
            }
        }
        Ok(())
    }

    pub fn root(&self) -> &Path {
        &self.out
    }

    fn record_path(&self, s: &ScanRef) -> PathBuf {
        self.out
            .join(STATE_DIR)
            .join("records")
            .join(&s.sequence)
            .join(format!("{}.json", s.id))
    }

    /// Where a scan's output files go (scan, labels).
    pub fn outputs(&self, s: &ScanRef) -> (PathBuf, PathBuf) {
        let (bin, label) = super::relative_output_paths(&s.sequence, &s.id);
        (self.out.join(bin), self.out.join(label))
    }

    /// The record of a scan some process of this run finished, with its outputs in place.
    pub fn finished(&self, s: &ScanRef) -> Result<Option<ScanRecord>> {
        let p = self.record_path(s);
        let (bin, label) = self.outputs(s);
        if !(p.exists() && bin.exists() && label.exists()) {
            return Ok(None);
        }
        read_record(&p).map(Some)
    }

    /// Mark a scan finished: its record, written after its outputs.
    pub fn record_finished(&self, s: &ScanRef, record: &ScanRecord) -> Result<()> {
        let text = serde_json::to_string(record).expect("record serialises");
        write_atomic_bytes(&self.record_path(s), text.as_bytes())
    }

    /// The record of a scan, whatever its outputs (None if it has none).
    pub fn record(&self, s: &ScanRef) -> Result<Option<ScanRecord>> {
        let p = self.record_path(s);
        if !p.exists() {
            return Ok(None);
        }
        read_record(&p).map(Some)
    }

    /// Write the dataset files (`files`: relative path and content) under the finalize lock,
    /// each only where it differs from the disk; then remove dead writers' temporaries.
    pub fn finalize(&self, files: &[(&str, &[u8])], scans: &[ScanRef]) -> Result<Finalization> {
        let lock = self.out.join(STATE_DIR).join(FINALIZE_LOCK);
        let mut attempts = 0;
        loop {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&lock)
            {
                Ok(mut f) => {
                    f.write_all(writer_tag().as_bytes())
                        .map_err(|e| Error::io(&lock, e))?;
                    break;
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && attempts < 3 => {
                    attempts += 1;
                    let holder = std::fs::read_to_string(&lock).unwrap_or_default();
                    let age = modified_age(&lock);
                    if !is_dead(holder.trim(), age) {
                        return Ok(Finalization::ByOther(holder.trim().to_string()));
                    }
                    // A dead process's lock: take it over.
                    let _ = std::fs::remove_file(&lock);
                }
                Err(e) => return Err(Error::io(&lock, e)),
            }
        }
        let result = (|| {
            let mut changed = false;
            for (name, bytes) in files {
                let p = self.out.join(name);
                if std::fs::read(&p).ok().as_deref() != Some(*bytes) {
                    write_atomic_bytes(&p, bytes)?;
                    changed = true;
                }
            }
            self.remove_dead_temporaries(scans)?;
            Ok(Finalization::Done { changed })
        })();
        let _ = std::fs::remove_file(&lock);
        result
    }

    /// Remove the temporaries (and staged claims) dead processes left.
    fn remove_dead_temporaries(&self, scans: &[ScanRef]) -> Result<()> {
        let state = self.out.join(STATE_DIR);
        let mut dirs: Vec<PathBuf> = vec![self.out.clone(), state.clone()];
        let mut seqs: Vec<&str> = scans.iter().map(|s| s.sequence.as_str()).collect();
        seqs.dedup();
        for seq in seqs {
            let d = self.out.join("sequences").join(seq);
            dirs.extend([d.join("velodyne"), d.join("labels")]);
            dirs.push(state.join("records").join(seq));
        }
        for d in dirs {
            let Ok(entries) = std::fs::read_dir(&d) else {
                continue;
            };
            for e in entries {
                let e = e.map_err(|e| Error::io(&d, e))?;
                let name = e.file_name().to_string_lossy().into_owned();
                if !(name.starts_with(TEMP_PREFIX) && name.ends_with(TEMP_SUFFIX)) {
                    continue;
                }
                let p = e.path();
                let writer = temporary_writer(&name)
                    .map(|(host, pid)| format!("{host}.{pid}"))
                    .unwrap_or_default();
                if !is_dead(&writer, modified_age(&p)) {
                    continue;
                }
                let gone = if p.is_dir() {
                    std::fs::remove_dir_all(&p)
                } else {
                    std::fs::remove_file(&p)
                };
                match gone {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(Error::io(&p, e))
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
}

fn read_record(path: &Path) -> Result<ScanRecord> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::invalid(path, format!("corrupt scan record: {e}")))
}

/// How long ago a file was last written (zero if that cannot be told).
fn modified_age(p: &Path) -> Duration {
    std::fs::metadata(p)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .unwrap_or(Duration::ZERO)
}

/// Whether the writer `host.pid` of a file last written `age` ago is gone: on this host, its
/// process no longer runs; elsewhere (or unknown), the file is older than `STALE_AFTER`.
fn is_dead(writer: &str, age: Duration) -> bool {
    let parsed = writer
        .rsplit_once('.')
        .and_then(|(host, pid)| Some((host, pid.parse::<u32>().ok()?)));
    match parsed {
        Some((host, pid)) if host == host_name() => pid != std::process::id() && !process_runs(pid),
        _ => age > STALE_AFTER,
    }
}

/// Whether process `pid` runs on this machine.
fn process_runs(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: signal 0 checks that the process exists and may be signalled, and sends nothing.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// A number no other claim of this process has used.
fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::DatasetIdentity;
    use crate::manifest::SamplingMode;

    fn identity(seed: u64) -> RunIdentity {
        RunIdentity {
            identity: DatasetIdentity {
                tool: "lidar-ood".into(),
                version: "0".into(),
                dataset: "d".into(),
                manifest_sha256: "ab".into(),
                split: "multi".into(),
                seed,
                sampling: SamplingMode::RangeImage,
                sensor_effects: crate::effects::SensorEffects::None,
                sequences: vec!["08".into()],
                limit: None,
            },
            shards: 4,
            source_sha256: crate::dataset::SOURCE_SHA256.into(),
        }
    }

    /// Threads released together at the claim, in a new folder each trial: every claim of the
    /// same identity succeeds, and of two identities exactly one wins, the other refused with
    /// the difference named; no staged claim is left.
    #[test]
    fn claims_made_at_the_same_instant_agree_on_one_identity() {
        let dir = tempfile::tempdir().unwrap();
        for trial in 0..40 {
            let out = dir.path().join(format!("t{trial}"));
            let two = trial % 2 == 1;
            let barrier = std::sync::Barrier::new(8);
            let results: Vec<(u64, std::result::Result<(), String>)> = std::thread::scope(|s| {
                let handles: Vec<_> = (0..8u64)
                    .map(|k| {
                        let (out, barrier) = (&out, &barrier);
                        let seed = if two { k % 2 } else { 0 };
                        s.spawn(move || {
                            barrier.wait();
                            let r = RunFolder::claim(out, &identity(seed), false)
                                .map(|_| ())
                                .map_err(|e| e.to_string());
                            (seed, r)
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            let recorded = RunIdentity::read(&out).unwrap().unwrap();
            for (seed, r) in &results {
                if *seed == recorded.identity.seed {
                    assert!(r.is_ok(), "trial {trial}: {r:?}");
                } else {
                    let e = r.as_ref().unwrap_err();
                    assert!(e.contains("seed"), "trial {trial}: {e}");
                }
            }
            let names: Vec<String> = std::fs::read_dir(&out)
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            assert_eq!(names, [STATE_DIR], "trial {trial}");
        }
    }

    #[test]
    fn a_folder_with_other_files_is_refused_and_a_finalized_one_is_not_written_again() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
        let e = RunFolder::claim(dir.path(), &identity(0), false)
            .err()
            .unwrap();
        assert!(e.to_string().contains("notes.txt"), "{e}");
        let out = dir.path().join("run");
        let folder = RunFolder::claim(&out, &identity(0), false).unwrap();
        let files: [(&str, &[u8]); 1] = [(DATASET_JSON, b"{}")];
        assert_eq!(
            folder.finalize(&files, &[]).unwrap(),
            Finalization::Done { changed: true }
        );
        assert_eq!(
            folder.finalize(&files, &[]).unwrap(),
            Finalization::Done { changed: false }
        );
        // A live process's lock: finalization is left to it.
        let lock = out.join(STATE_DIR).join(FINALIZE_LOCK);
        std::fs::write(&lock, "another-host.1").unwrap();
        assert_eq!(
            folder.finalize(&files, &[]).unwrap(),
            Finalization::ByOther("another-host.1".into())
        );
        // A dead one's (this host, a reaped pid) is taken over.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        std::fs::write(&lock, format!("{}.{pid}", host_name())).unwrap();
        assert_eq!(
            folder.finalize(&files, &[]).unwrap(),
            Finalization::Done { changed: false }
        );
        assert!(!lock.exists());
    }

    #[test]
    fn a_writer_is_dead_when_its_process_is_gone_or_its_file_is_old() {
        let me = writer_tag();
        assert!(
            !is_dead(&me, Duration::from_secs(3600)),
            "this process lives"
        );
        // A child that has exited and been reaped.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        assert!(is_dead(&format!("{}.{pid}", host_name()), Duration::ZERO));
        let elsewhere = "another-host.123";
        assert!(!is_dead(elsewhere, Duration::from_secs(60)));
        assert!(is_dead(elsewhere, STALE_AFTER + Duration::from_secs(1)));
        assert!(!is_dead("", Duration::ZERO));
    }
}
