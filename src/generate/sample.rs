//! Stage "sample": what to insert into a scan (§1-2).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::manifest::{ClassTable, SplitRules};

use super::models::MeshCache;

/// One object to insert, before placement.
#[derive(Debug, Clone)]
pub struct ObjectDraw {
    pub class: String,
    pub model: usize,
    /// Largest bounding-box extent in metres.
    pub size_m: f64,
    pub yaw: f64,
}

/// Bernoulli per scan, then the object count, then class / model / size / yaw per object.
/// Every class of the table is drawn with equal probability; the model uniformly within it.
pub fn draw_objects(
    split: &SplitRules,
    classes: &ClassTable,
    models: &MeshCache,
    rng: &mut ChaCha8Rng,
) -> Vec<ObjectDraw> {
    if rng.random::<f64>() >= split.anomalous_fraction {
        return Vec::new();
    }
    let u: f64 = rng.random();
    let mut acc = 0.0;
    let mut count = split.object_count_probs.len();
    for (k, p) in split.object_count_probs.iter().enumerate() {
        acc += p;
        if u < acc {
            count = k + 1;
            break;
        }
    }
    (0..count)
        .map(|_| {
            let class = &classes.classes[rng.random_range(0..classes.classes.len())];
            let model = rng.random_range(0..models.models_of(&class.name));
            let [lo, hi] = class.size_m;
            let size_m = if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            };
            let yaw = rng.random_range(0.0..std::f64::consts::TAU);
            ObjectDraw {
                class: class.name.clone(),
                model,
                size_m,
                yaw,
            }
        })
        .collect()
}
