//! Reading a method's predictions: `sequences/<seq>/scores/<id>.{txt,bin,npy}` (one score per
//! point), optional `sequences/<seq>/predictions/<id>.label` (semantics) and STU-layout
//! instance predictions `<dir>/<seq>/<id>.label`.

use std::collections::BTreeSet;
use std::ops::Deref;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::Mapped;
use crate::layout::ScanRef;

pub struct Method {
    pub name: String,
    pub root: PathBuf,
    pub instances: Option<PathBuf>,
    /// Without instance files: cluster instances from the scores (`--instances-from-scores`).
    pub clustering: Option<super::cluster::Clustering>,
    pub has_semantics: bool,
}

impl Method {
    pub fn new(root: &Path, instances: Option<PathBuf>) -> Result<Self> {
        if !root.is_dir() {
            return Err(Error::invalid(root, "predictions folder does not exist"));
        }
        let name = root
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| root.display().to_string());
        let seq = root.join("sequences");
        let has_semantics = seq.is_dir()
            && std::fs::read_dir(&seq)
                .map_err(|e| Error::io(&seq, e))?
                .flatten()
                .any(|e| e.path().join("predictions").is_dir());
        Ok(Method {
            name,
            root: root.to_path_buf(),
            instances,
            clustering: None,
            has_semantics,
        })
    }

    /// The one score file of scan `s`: `.txt`, `.bin` or `.npy`. Two of them for one scan are
    /// an error: which one a method meant (a stale `.txt` beside a new `.bin`) is not ours to
    /// guess.
    pub fn score_path(&self, s: &ScanRef) -> Result<PathBuf> {
        let dir = self.root.join("sequences").join(&s.sequence).join("scores");
        let mut present = ["txt", "bin", "npy"]
            .into_iter()
            .map(|ext| dir.join(format!("{}.{ext}", s.id)))
            .filter(|p| p.exists());
        match (present.next(), present.next()) {
            (Some(p), None) => Ok(p),
            (Some(p), Some(q)) => Err(Error::invalid(
                &q,
                format!(
                    "two score files for scan {}: this one and {}; keep one",
                    s.key(),
                    p.display()
                ),
            )),
            (None, _) => Err(Error::invalid(
                dir.join(&s.id),
                format!(
                    "missing prediction: no scores for scan {} ({}.txt, .bin or .npy)",
                    s.key(),
                    s.id
                ),
            )),
        }
    }

    pub fn semantic_path(&self, s: &ScanRef) -> PathBuf {
        self.root
            .join("sequences")
            .join(&s.sequence)
            .join("predictions")
            .join(format!("{}.label", s.id))
    }

    pub fn instance_path(&self, s: &ScanRef) -> Option<PathBuf> {
        let dir = self.instances.as_ref()?;
        let stu = dir.join(&s.sequence).join(format!("{}.label", s.id));
        let kitti = dir
            .join("sequences")
            .join(&s.sequence)
            .join(format!("{}.label", s.id));
        Some(if !stu.exists() && kitti.exists() {
            kitti
        } else {
            stu
        })
    }

    /// Every scan has its files, and no file is left over (a mismatch means the predictions
    /// belong to another dataset or split).
    pub fn check_files(&self, scans: &[ScanRef]) -> Result<()> {
        let seq_root = self.root.join("sequences");
        if !seq_root.is_dir() {
            return Err(Error::invalid(
                &self.root,
                "empty predictions folder: no sequences/<seq>/scores here",
            ));
        }
        let wanted: BTreeSet<(String, String)> = scans
            .iter()
            .map(|s| (s.sequence.clone(), s.id.clone()))
            .collect();
        let mut found = 0usize;
        for e in std::fs::read_dir(&seq_root).map_err(|e| Error::io(&seq_root, e))? {
            let seq_dir = e.map_err(|e| Error::io(&seq_root, e))?.path();
            let seq = seq_dir
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            for sub in ["scores", "predictions"] {
                let dir = seq_dir.join(sub);
                if !dir.is_dir() {
                    continue;
                }
                for f in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
                    let p = f.map_err(|e| Error::io(&dir, e))?.path();
                    let id = p
                        .file_stem()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .to_string();
                    if !wanted.contains(&(seq.clone(), id)) {
                        return Err(Error::invalid(
                            &p,
                            "extra prediction file: the dataset has no such scan",
                        ));
                    }
                    found += (sub == "scores") as usize;
                }
            }
        }
        if found == 0 {
            return Err(Error::invalid(
                &self.root,
                "empty predictions folder: no score files",
            ));
        }
        for s in scans {
            self.score_path(s)?;
            if self.has_semantics && !self.semantic_path(s).exists() {
                return Err(Error::invalid(
                    self.semantic_path(s),
                    format!("missing semantic prediction for scan {}", s.key()),
                ));
            }
            if let Some(p) = self.instance_path(s) {
                if !p.exists() {
                    return Err(Error::invalid(
                        &p,
                        format!("missing instance prediction for scan {}", s.key()),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// `f` of a file's bytes, read in place.
fn with_file<T>(path: &Path, f: impl FnOnce(&[u8]) -> Result<T>) -> Result<T> {
    let bytes = Mapped::<u8>::open(path)?.unwrap_or_else(|_| unreachable!("every size is bytes"));
    f(&bytes)
}

/// Scores of one scan as float32 (as the STU script casts them), checked against the point count.
pub fn read_scores(path: &Path, points: usize) -> Result<Vec<f32>> {
    let mut v = Vec::new();
    let scores = scan_scores(path, points, &mut v)?;
    Ok(match scores {
        ScanScores::Mapped(m) => m.to_vec(),
        ScanScores::Parsed(_) => v,
    })
}

/// One scan's scores as [`read_scores`] checks them: a `.bin` file read in place, any other
/// parsed into `buf` (reused from scan to scan).
pub enum ScanScores<'a> {
    Mapped(Mapped<f32>),
    Parsed(&'a [f32]),
}

impl Deref for ScanScores<'_> {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match self {
            ScanScores::Mapped(m) => m,
            ScanScores::Parsed(v) => v,
        }
    }
}

/// [`ScanScores`] of the file at `path`, which must hold `points` finite scores.
pub fn scan_scores<'a>(
    path: &Path,
    points: usize,
    buf: &'a mut Vec<f32>,
) -> Result<ScanScores<'a>> {
    if path.extension().and_then(|e| e.to_str()) == Some("bin") {
        let scores = Mapped::<f32>::open(path)?.map_err(|size| {
            Error::invalid(
                path,
                format!("size {size} bytes is not a multiple of 4 (float32 scores)"),
            )
        })?;
        if let Some(i) = crate::io::first_non_finite::<1>(bytemuck::cast_slice(&scores)) {
            return Err(Error::invalid(
                path,
                format!("score {i} is {} (scores must be finite)", scores[i]),
            ));
        }
        check_count(path, scores.len(), points)?;
        return Ok(ScanScores::Mapped(scores));
    }
    with_file(path, |bytes| parse_scores(path, points, buf, bytes))?;
    Ok(ScanScores::Parsed(buf))
}

fn parse_scores(path: &Path, points: usize, out: &mut Vec<f32>, bytes: &[u8]) -> Result<()> {
    *out = if path.extension().and_then(|e| e.to_str()) == Some("npy") {
        NpyScores::open(path, bytes)?.read(path)?
    } else {
        let mut v = std::mem::take(out);
        v.clear();
        v.reserve(points);
        super::text_scores::parse(path, bytes, &mut v)?;
        v
    };
    check_count(path, out.len(), points)
}

fn check_count(path: &Path, scores: usize, points: usize) -> Result<()> {
    if scores != points {
        return Err(Error::invalid(
            path,
            format!("{scores} scores but the scan has {points} points"),
        ));
    }
    Ok(())
}

/// A `.npy` score file (`np.save`): a 1-D, C-order, little-endian float16, float32 or float64
/// array, checked from its header before any data is read.
struct NpyScores<'a> {
    file: npyz::NpyFile<&'a [u8]>,
    width: u64,
}

impl<'a> NpyScores<'a> {
    fn open(path: &Path, bytes: &'a [u8]) -> Result<Self> {
        let bad = |m: String| Error::invalid(path, m);
        let mut data = bytes;
        let header = npyz::NpyHeader::from_reader(&mut data)
            .map_err(|e| bad(format!("not a readable .npy file: {e}")))?;
        let file = npyz::NpyFile::with_header(header, data);
        let shape = file.shape().to_vec();
        if shape.len() != 1 {
            return Err(bad(format!(
                "scores must be a 1-D array, this one has shape {shape:?}"
            )));
        }
        if file.order() == npyz::Order::Fortran {
            return Err(bad("Fortran-ordered array: save scores in C order".into()));
        }
        let dtype = file.dtype();
        let npyz::DType::Plain(t) = &dtype else {
            return Err(bad(format!("dtype {} is not a float", dtype.descr())));
        };
        if t.type_char() != npyz::TypeChar::Float || ![2, 4, 8].contains(&t.size_field()) {
            return Err(bad(format!(
                "dtype {} is not float16, float32 or float64",
                dtype.descr()
            )));
        }
        if t.endianness() == npyz::Endianness::Big {
            return Err(bad(format!(
                "dtype {} is big-endian: save little-endian scores",
                dtype.descr()
            )));
        }
        let (len, width) = (shape[0], t.size_field());
        // The header is not trusted for allocation: the data must be there.
        if (data.len() as u64) < len.saturating_mul(width) {
            return Err(bad(format!(
                "truncated: the header announces {len} scores ({} bytes), the file holds {} bytes of data",
                len.saturating_mul(width),
                data.len()
            )));
        }
        Ok(NpyScores { file, width })
    }

    /// The scores as float32 (float64 rounded once, as `.astype(np.float32)`), all finite.
    fn read(self, path: &Path) -> Result<Vec<f32>> {
        let bad = |e: std::io::Error| Error::invalid(path, format!("unreadable .npy data: {e}"));
        let v: Vec<f32> = match self.width {
            2 => self
                .file
                .into_vec::<half::f16>()
                .map_err(bad)?
                .into_iter()
                .map(f32::from)
                .collect(),
            4 => self.file.into_vec::<f32>().map_err(bad)?,
            _ => self
                .file
                .into_vec::<f64>()
                .map_err(bad)?
                .into_iter()
                .map(|x| x as f32)
                .collect(),
        };
        if let Some(i) = crate::io::first_non_finite::<1>(bytemuck::cast_slice(&v)) {
            return Err(Error::invalid(
                path,
                format!("score {i} is {} (scores must be finite)", v[i]),
            ));
        }
        Ok(v)
    }
}
