//! Stage "shade": Lambertian intensity of object points (§5).

use crate::effects::IntensityResponse;
use crate::intensity::IntensityGrid;
use crate::math::gaussian;
use rand_chacha::ChaCha8Rng;

/// Intensity statistics of the real scan the objects go into (computed by `ScanIndex`), and
/// the grid its sensor writes values on (None: continuous values).
#[derive(Debug, Clone, Default)]
pub struct ScanIntensity {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub grid: Option<IntensityGrid>,
}

impl ScanIntensity {
    /// The grid's step as a dataset records it, `continuous` without one.
    pub fn resolution(&self) -> String {
        IntensityGrid::resolution_of(self.grid.as_ref())
    }
}

/// What an object is made of, with the table it belongs to: its ρ, the table's mean ρ̄ and
/// the noise as a fraction of the scan's mean.
#[derive(Debug, Clone, Copy)]
pub struct Material {
    pub rho: f64,
    pub rho_mean: f64,
    pub noise_fraction: f64,
}

/// One object point as the beam sees it: unit beam direction, range, face normal.
#[derive(Debug, Clone, Copy)]
pub struct BeamHit {
    pub direction: [f64; 3],
    pub range: f64,
    pub normal: [f64; 3],
}

/// i = ρ |⟨n, r̂⟩| / d², scaled so the object's mean is scan_mean · ρ / ρ̄, plus
/// N(0, σ · scan_mean), clamped to the scan's own range (within [0, max]), then put on the
/// scan's intensity grid when it has one. One value per hit. With the scan's own `response`
/// (`--sensor-effects scan`), the scaled value is the expectation the sensor's response
/// draws from (its zeros, its spread) instead of the Gaussian, and the scan's typical level
/// (`IntensityResponse::level`) stands for its mean.
pub fn object_intensity(
    material: &Material,
    scan: &ScanIntensity,
    hits: &[BeamHit],
    response: Option<&IntensityResponse>,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let Material {
        rho,
        rho_mean,
        noise_fraction,
    } = *material;
    let raw: Vec<f64> = hits
        .iter()
        .map(|h| {
            let (d, n, r) = (h.direction, h.normal, h.range);
            rho * (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]).abs() / (r * r)
        })
        .collect();
    let raw_mean = raw.iter().sum::<f64>() / raw.len().max(1) as f64;
    // With the scan's response (effects), its typical level stands for the paper's mean.
    let level = response.map_or(scan.mean, |r| r.level);
    let target = level * rho / rho_mean;
    let gain = if raw_mean > 0.0 {
        target / raw_mean
    } else {
        0.0
    };
    let sigma = (noise_fraction * scan.mean).max(0.0);
    let (lo, hi) = (scan.min.max(0.0), scan.max.max(0.0));
    // Read on real objects, the object reads as one of them does, drawn by its median range.
    let response = response.map(|r| {
        let mut ranges: Vec<f64> = hits.iter().map(|h| h.range).collect();
        r.for_object(
            crate::rings::median(&mut ranges).unwrap_or(0.0),
            hits.len(),
            rng,
        )
    });
    raw.into_iter()
        .zip(hits)
        .map(|(v, hit)| {
            let base = if raw_mean > 0.0 { v * gain } else { target };
            let v = match &response {
                Some(r) => r.draw(base, hit.range, rng),
                None => base + gaussian(rng, sigma),
            };
            let v = v.clamp(lo, hi);
            match &scan.grid {
                Some(grid) => grid.snap(v),
                None => v as f32,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A continuous scan of intensities 0-0.99 with mean `mean`.
    fn scan_of_mean(mean: f64) -> ScanIntensity {
        ScanIntensity {
            mean,
            min: 0.0,
            max: 0.99,
            grid: None,
        }
    }

    fn shade(rho: f64, beams: &[([f64; 3], f64)], normals: &[[f64; 3]]) -> Vec<f32> {
        let scan = scan_of_mean(0.3);
        let material = Material {
            rho,
            rho_mean: 0.4,
            noise_fraction: 0.0,
        };
        let hits: Vec<BeamHit> = beams
            .iter()
            .zip(normals)
            .map(|(&(direction, range), &normal)| BeamHit {
                direction,
                range,
                normal,
            })
            .collect();
        object_intensity(
            &material,
            &scan,
            &hits,
            None,
            &mut ChaCha8Rng::seed_from_u64(7),
        )
    }

    #[test]
    fn brighter_material_brighter_mean_and_facing_beats_grazing() {
        let beams = [([1.0, 0.0, 0.0], 10.0), ([1.0, 0.0, 0.0], 10.0)];
        let normals = [[-1.0, 0.0, 0.0], [-0.1, 0.995, 0.0]];
        let a = shade(0.6, &beams, &normals);
        let b = shade(0.25, &beams, &normals);
        let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        assert!(mean(&a) > mean(&b));
        assert!((mean(&b) - 0.3 * 0.25 / 0.4).abs() < 1e-6);
        assert!(a[0] > a[1], "facing {} vs grazing {}", a[0], a[1]);
        assert!(a.iter().all(|&v| (0.0..=0.99).contains(&v)));
    }

    /// With the scan's response (effects), an object of mean reflectivity reads at the scan's
    /// typical level, not at its arithmetic mean (here 0.1 against 0.3; a response of no
    /// zeros and every ratio 1, so the values are the scaled expectations themselves).
    #[test]
    fn with_effects_the_objects_mean_is_the_scans_typical_level() {
        let response = IntensityResponse {
            level: 0.1,
            level_edges: Vec::new(),
            zero_share: vec![[0.0; 11]; 4],
            returns: vec![[100; 11]; 4],
            ratios: vec![vec![1.0]; 4],
            level_ratios: Vec::new(),
            objects: Vec::new(),
        };
        let scan = scan_of_mean(0.3);
        let material = Material {
            rho: 0.4,
            rho_mean: 0.4,
            noise_fraction: 0.0,
        };
        let hits = [
            BeamHit {
                direction: [1.0, 0.0, 0.0],
                range: 10.0,
                normal: [-1.0, 0.0, 0.0],
            },
            BeamHit {
                direction: [1.0, 0.0, 0.0],
                range: 10.0,
                normal: [-0.6, 0.8, 0.0],
            },
        ];
        let v = object_intensity(
            &material,
            &scan,
            &hits,
            Some(&response),
            &mut ChaCha8Rng::seed_from_u64(7),
        );
        let mean = v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        assert!((mean - 0.1).abs() < 1e-6, "{v:?}");
    }
}
