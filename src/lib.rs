//! lidar-ood: regenerate, score and visualize 3D LiDAR anomaly segmentation benchmarks.
//!
//! The protocol is `PROTOCOL.md` of the project; dataset differences live in `manifests/`.

pub mod baselines;
pub mod dataset;
pub mod error;
pub mod generate;
pub mod inspect;
pub mod io;
pub mod layout;
pub mod manifest;
pub mod math;
pub mod mesh;
pub mod modelnet;
pub mod score;
pub mod synth;
pub mod verify;
pub mod viz;

pub use error::{Error, Result};
