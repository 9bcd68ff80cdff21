//! Transcendental functions for everything that shapes output bytes, from the pure-Rust `libm`
//! crate rather than the platform's C library, so a dataset is bit-identical on glibc, musl and
//! macOS alike (§7). `sqrt` and the basic operations are IEEE-exact
//! everywhere and stay as they are.

use rand::Rng;

#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

#[inline]
pub fn asin(x: f64) -> f64 {
    libm::asin(x)
}

#[inline]
pub fn atan(x: f64) -> f64 {
    libm::atan(x)
}

#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

#[inline]
pub fn hypot(x: f64, y: f64) -> f64 {
    libm::hypot(x, y)
}

#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}

#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// Azimuths (degrees, ±180) of the points of one ring, each with its tag, put in order along
/// the turn the short way round the ±180° seam: sorted (stable, so equal azimuths keep their
/// order), then, when the widest gap between neighbours (the first of equal ones) is wider
/// than the one across the seam, started after it and unwrapped (+360° past the seam).
pub fn along_turn<T>(az: &mut [(f64, T)]) {
    az.sort_by(|a, b| a.0.total_cmp(&b.0));
    if az.len() < 2 {
        return;
    }
    let (gap_at, gap) = (az.windows(2).enumerate())
        .map(|(k, w)| (k, w[1].0 - w[0].0))
        .fold((0, 0.0), |best, g| if g.1 > best.1 { g } else { best });
    let wrap_gap = az[0].0 + 360.0 - az[az.len() - 1].0;
    if gap > wrap_gap {
        az.rotate_left(gap_at + 1);
        let lo = az[0].0;
        for a in az.iter_mut() {
            if a.0 < lo {
                a.0 += 360.0;
            }
        }
    }
}

/// A N(0, σ) sample by Box–Muller on two uniforms of the stream (portable, unlike a ziggurat
/// that calls the platform's `exp`).
pub fn gaussian(rng: &mut impl Rng, sigma: f64) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]: ln is finite
    let u2: f64 = rng.random();
    sigma * (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)
}

/// Matplotlib's plasma colormap (9 stops, linear in between), t in [0, 1].
pub fn plasma(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 9] = [
        [13.0, 8.0, 135.0],
        [75.0, 3.0, 161.0],
        [125.0, 3.0, 168.0],
        [168.0, 34.0, 150.0],
        [203.0, 70.0, 121.0],
        [229.0, 107.0, 93.0],
        [248.0, 148.0, 65.0],
        [253.0, 195.0, 40.0],
        [240.0, 249.0, 33.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 8.0;
    let (k, f) = ((t.floor() as usize).min(7), t - (t.floor()).min(7.0));
    let c = |i: usize| STOPS[k][i] + (STOPS[k + 1][i] - STOPS[k][i]) * f;
    [c(0) as u8, c(1) as u8, c(2) as u8]
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    #[test]
    fn gaussian_has_the_asked_spread() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 200_000;
        let v: Vec<f64> = (0..n).map(|_| super::gaussian(&mut rng, 2.0)).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.02, "{mean}");
        assert!((var.sqrt() - 2.0).abs() < 0.02, "{}", var.sqrt());
    }

    #[test]
    fn matches_the_platform_to_an_ulp_or_so() {
        for &x in &[0.1, 0.7, -1.3, 2.9] {
            assert!((super::atan2(x, 0.3) - x.atan2(0.3)).abs() < 1e-15);
            assert!((super::sin_cos(x).0 - x.sin()).abs() < 1e-15);
        }
    }

    #[test]
    fn plasma_ends_and_monotone_red() {
        assert_eq!(super::plasma(0.0), [13, 8, 135]);
        assert_eq!(super::plasma(1.0), [240, 249, 33]);
        assert_eq!(super::plasma(f64::NAN), [13, 8, 135]);
        assert!(super::plasma(0.5)[0] > super::plasma(0.25)[0]);
    }
}
