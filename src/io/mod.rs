//! On-disk formats: SemanticKITTI scans and labels, nuScenes sweeps, atomic writes, files read
//! in place.

mod atomic;
mod mapped;
mod scan;

pub use atomic::{
    host_name, temporary_writer, write_atomic, write_atomic_bytes, write_atomic_hashed, writer_tag,
    TEMP_PREFIX, TEMP_SUFFIX,
};
pub use mapped::Mapped;
pub use scan::{
    first_non_finite, label_bytes, map_labeled_scan, read_labeled_scan, read_labeled_scan_into,
    read_labels, read_labels_for, read_nuscenes_sweep, read_scan, scan_bytes, write_labels,
    write_scan, Label, Point, SweepPoint,
};
