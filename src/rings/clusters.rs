//! Rings of a scan whose points are in no known order, by clustering their elevations.
//!
//! Elevation alone does not separate rings: a laser 0.2 m off the origin lifts a point 3 m
//! away by 4°, more than the spacing of 64 rings, so bands of elevation cross. But each ring is
//! one line el = θ + asin(h x) in the plane of x = 1 / R and el, and every point of it votes,
//! for each offset h on a grid, for the θ that would put it on such a line. A ring is the peak
//! of those votes at its own (h, θ), whatever the ranges its points lie at. Rings are taken
//! one peak at a time (the largest, its points' votes withdrawn, the next), then refined by
//! giving every point to the nearest ring model and refitting, until nothing moves.
//!
//! Two refinements came from scans where the plain method failed (synthetic KITTI, seed 3,
//! scans 9 and 24; seed 0, scan 32): a coarse peak is resolved on a finer grid before its ring
//! is fitted, and two models that cross among their own points are uncrossed.
//!
//! The answer is checked before it is used: neighbouring rings must lie apart by several times
//! their own spread, and the caller checks the count against the sensor's beams. This recovers
//! a raw KITTI scan; in motion-compensated scans (SemanticKITTI's, nuScenes's sweeps) each
//! firing was seen from where the car was at its time, so a ring's elevation bends with
//! azimuth (nuScenes's lower rings by ±1°): no one line holds it, the peaks fragment, and the
//! check refuses them.

use super::{beyond_fit_range, elevation_deg, fit_ring, fit_rings, range_m, Fit};
use crate::io::Point;
use crate::math::asin;

/// The offset grid of the votes: −10 to 50 cm by 1 cm (where lasers are mounted).
const H_MIN_M: f64 = -0.10;
const H_STEP_M: f64 = 0.01;
const H_CELLS: usize = 61;
/// The elevation bin of the votes, degrees.
const BIN_DEG: f64 = 0.02;
/// At most about this many points vote (an even subsample of the scan).
const VOTERS: usize = 30_000;
const MAX_RINGS: usize = 256;
/// A ring model needs this many points.
const MIN_RING_POINTS: usize = 20;
const REFINE_PASSES: usize = 8;
const UNCROSS_ROUNDS: usize = 8;
/// Neighbouring rings must be this many times their larger median residual apart (at 10 m).
const SEPARATION: f64 = 4.0;

/// A ring's model while clustering.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Line {
    theta_deg: f64,
    h_m: f64,
    residual_deg: f64,
}

impl Line {
    fn of(fit: &Fit) -> Line {
        Line {
            theta_deg: fit.theta,
            h_m: fit.h,
            residual_deg: fit.residual,
        }
    }

    /// Elevation at 1 / R = `x`, degrees.
    fn elevation_at(&self, x: f64) -> f64 {
        self.theta_deg + asin_small(self.h_m * x).to_degrees()
    }
}

/// asin by its series where the argument is small (|u| ≤ 0.3: a laser ≤ 50 cm off, ≥ 1.7 m
/// away; error below 1e-7 rad), portable `asin` beyond: the assignment evaluates every model at
/// every point.
fn asin_small(u: f64) -> f64 {
    if u.abs() <= 0.3 {
        let u2 = u * u;
        u * (1.0 + u2 * (1.0 / 6.0 + u2 * (3.0 / 40.0 + u2 * (5.0 / 112.0 + u2 * (35.0 / 1152.0)))))
    } else {
        asin(u.clamp(-1.0, 1.0))
    }
}

/// Each point's ring, top to bottom, or why the elevations do not give clean rings.
pub(super) fn rings_by_elevation(points: &[Point]) -> Result<Vec<u16>, String> {
    let far: Vec<usize> = (0..points.len())
        .filter(|&i| beyond_fit_range(&points[i]) && points[i][..3].iter().all(|v| v.is_finite()))
        .collect();
    let stride = far.len().div_ceil(VOTERS).max(1);
    let voters: Vec<usize> = far.iter().step_by(stride).copied().collect();
    let x: Vec<f64> = voters.iter().map(|&i| 1.0 / range_m(&points[i])).collect();
    let el: Vec<f64> = voters.iter().map(|&i| elevation_deg(&points[i])).collect();
    if voters.len() < 1000 {
        return Err(format!(
            "{} points lie beyond 2.5 m, too few to cluster their elevations",
            voters.len()
        ));
    }
    let mut lines = refine(points, &voters, &x, &el, peaks(points, &voters, &x, &el));
    for _ in 0..UNCROSS_ROUNDS {
        match uncross(points, &x, &el, &voters, &lines) {
            Some(better) => lines = refine(points, &voters, &x, &el, better),
            None => break,
        }
    }
    if lines.is_empty() {
        return Err("clustering the elevations found no ring".into());
    }
    // Top to bottom, by elevation at 10 m.
    lines.sort_by(|a, b| b.elevation_at(0.1).total_cmp(&a.elevation_at(0.1)));
    for (k, w) in lines.windows(2).enumerate() {
        let apart = w[0].elevation_at(0.1) - w[1].elevation_at(0.1);
        let spread = w[0].residual_deg.max(w[1].residual_deg);
        if apart < SEPARATION * spread {
            return Err(format!(
                "clustering the elevations found {} rings, but rings {k} and {} are {apart:.3}° \
                 apart at 10 m with points {spread:.3}° off their models: not separate lasers \
                 (the rings of a scan taken while the car moved bend with azimuth)",
                lines.len(),
                k + 1
            ));
        }
    }
    Ok(points
        .iter()
        .map(|p| {
            // Points nearer than the last-resort range (nuScenes's at the origin) go by their
            // elevation there; they are in no cell of the native grid anyway.
            let x = 1.0 / range_m(p).max(super::LAST_RESORT_RANGE_M);
            nearest(&lines, x, elevation_deg(p)) as u16
        })
        .collect())
}

fn nearest(lines: &[Line], x: f64, el: f64) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (k, l) in lines.iter().enumerate() {
        let d = (el - l.elevation_at(x)).abs();
        if d < best.0 {
            best = (d, k);
        }
    }
    best.1
}

/// Ring models one vote peak at a time.
fn peaks(points: &[Point], voters: &[usize], x: &[f64], el: &[f64]) -> Vec<Line> {
    let h = |j: usize| H_MIN_M + H_STEP_M * j as f64;
    // θ each voter votes for at each h; bins from the lowest vote, with an empty bin each side.
    let theta: Vec<f64> = (0..voters.len())
        .flat_map(|i| (0..H_CELLS).map(move |j| (i, j)))
        .map(|(i, j)| el[i] - asin_small(h(j) * x[i]).to_degrees())
        .collect();
    let lo = theta.iter().copied().fold(f64::INFINITY, f64::min) - BIN_DEG;
    let bin: Vec<u32> = theta
        .iter()
        .map(|t| ((t - lo) / BIN_DEG).floor() as u32)
        .collect();
    let bins = *bin.iter().max().unwrap_or(&0) as usize + 2;
    let mut votes = vec![0u32; H_CELLS * bins];
    for (k, &b) in bin.iter().enumerate() {
        votes[(k % H_CELLS) * bins + b as usize] += 1;
    }
    let mut alive = vec![true; voters.len()];
    let min_votes = (voters.len() / 500).max(30) as u32;
    let mut lines = Vec::new();
    while lines.len() < MAX_RINGS {
        let (best, at) = largest_peak(&votes, bins);
        if best < min_votes {
            break;
        }
        let (j, b) = at;
        let in_peak: Vec<usize> = (0..voters.len())
            .filter(|&i| alive[i] && bin[i * H_CELLS + j].abs_diff(b as u32) <= 1)
            .collect();
        let peak = fine_peak(x, el, &in_peak, h(j), lo + (b as f64 + 0.5) * BIN_DEG);
        // Fitted on the points of the fine peak: where two rings share a coarse cell (on flat
        // ground a ring's votes are a ridge along h), a fit of all of the cell's points is a
        // line between them.
        let core: Vec<usize> = (in_peak.iter())
            .filter(|&&i| (el[i] - peak.elevation_at(x[i])).abs() <= 2.0 * FINE_BIN_DEG)
            .map(|&i| voters[i])
            .collect();
        let line = fit_ring(points, &core, None).map_or(peak, |f| Line::of(&f));
        // The ring's points: within 3 robust sigmas of its model, and the peak's own.
        let tol = (3.0 * 1.4826 * line.residual_deg).max(1.5 * BIN_DEG);
        let mut taken = in_peak;
        taken.extend(
            (0..voters.len())
                .filter(|&i| alive[i] && (el[i] - line.elevation_at(x[i])).abs() <= tol),
        );
        for i in taken {
            if std::mem::replace(&mut alive[i], false) {
                for jj in 0..H_CELLS {
                    votes[jj * bins + bin[i * H_CELLS + jj] as usize] -= 1;
                }
            }
        }
        lines.push(line);
    }
    lines
}

/// The fine grid a coarse peak is resolved on: ±1 coarse offset cell by 0.5 mm, ±5 coarse bins
/// by 0.002°.
const FINE_H_STEP_M: f64 = 0.0005;
const FINE_H_CELLS: usize = 41;
const FINE_BIN_DEG: f64 = 0.002;
const FINE_BINS: usize = 100;

/// The peak of the votes of `members` (voters) on the fine grid about a coarse peak at
/// (`h0`, `theta0`).
fn fine_peak(x: &[f64], el: &[f64], members: &[usize], h0: f64, theta0: f64) -> Line {
    let lo = theta0 - 0.5 * FINE_BINS as f64 * FINE_BIN_DEG;
    let h = |j: usize| h0 + FINE_H_STEP_M * (j as f64 - (FINE_H_CELLS / 2) as f64);
    let mut votes = vec![0u32; FINE_H_CELLS * FINE_BINS];
    for j in 0..FINE_H_CELLS {
        for &i in members {
            let t = el[i] - asin_small(h(j) * x[i]).to_degrees();
            let b = ((t - lo) / FINE_BIN_DEG).floor();
            if (0.0..FINE_BINS as f64).contains(&b) {
                votes[j * FINE_BINS + b as usize] += 1;
            }
        }
    }
    let at = match largest_peak(&votes, FINE_BINS) {
        (0, _) => (FINE_H_CELLS / 2, FINE_BINS / 2),
        (_, at) => at,
    };
    Line {
        theta_deg: lo + (at.1 as f64 + 0.5) * FINE_BIN_DEG,
        h_m: h(at.0),
        residual_deg: BIN_DEG,
    }
}

/// The largest sum of votes over three neighbouring bins of a row of `bins` (rows are offset
/// cells), and its (row, bin), the first in that order on ties.
fn largest_peak(votes: &[u32], bins: usize) -> (u32, (usize, usize)) {
    let (mut best, mut at) = (0u32, (0usize, 0usize));
    for (j, row) in votes.chunks_exact(bins).enumerate() {
        for b in 1..bins - 1 {
            let s = row[b - 1] + row[b] + row[b + 1];
            if s > best {
                best = s;
                at = (j, b);
            }
        }
    }
    (best, at)
}

/// Every voter to its nearest model, every model refitted on its voters (a model of too few
/// is dropped), until the models stay where they are.
fn refine(
    points: &[Point],
    voters: &[usize],
    x: &[f64],
    el: &[f64],
    mut lines: Vec<Line>,
) -> Vec<Line> {
    for _ in 0..REFINE_PASSES {
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); lines.len()];
        for i in 0..voters.len() {
            members[nearest(&lines, x[i], el[i])].push(voters[i]);
        }
        members.retain(|m| m.len() >= MIN_RING_POINTS);
        let next: Vec<Line> = (fit_rings(points, &members).iter().flatten())
            .map(Line::of)
            .collect();
        let settled = next == lines;
        lines = next;
        if settled {
            break;
        }
    }
    lines
}

/// Two rings whose points lie at about one range (flat ground) can be fitted as two lines that
/// cross among their points, each holding one ring's near points and the other's far ones.
/// Per pair of neighbouring models that cross where their points are: the points beyond the
/// crossing swapped and both refitted; the models with the smaller total |residual| of the
/// pair's points are kept. The first pair improved so, or None.
fn uncross(
    points: &[Point],
    x: &[f64],
    el: &[f64],
    voters: &[usize],
    lines: &[Line],
) -> Option<Vec<Line>> {
    let mut sorted = lines.to_vec();
    sorted.sort_by(|a, b| b.elevation_at(0.1).total_cmp(&a.elevation_at(0.1)));
    let owner: Vec<usize> = (0..voters.len())
        .map(|i| nearest(&sorted, x[i], el[i]))
        .collect();
    for k in 0..sorted.len().saturating_sub(1) {
        let (a, b) = (sorted[k], sorted[k + 1]);
        if (a.h_m - b.h_m).abs() < 1e-9 {
            continue;
        }
        // el_a(x) = el_b(x) at about x_c (asin(h x) ≈ h x).
        let xc = (b.theta_deg - a.theta_deg).to_radians() / (a.h_m - b.h_m);
        let pair: Vec<usize> = (0..voters.len())
            .filter(|&i| owner[i] == k || owner[i] == k + 1)
            .collect();
        let beyond = pair.iter().filter(|&&i| x[i] > xc).count();
        if beyond < MIN_RING_POINTS || pair.len() - beyond < MIN_RING_POINTS {
            continue;
        }
        let cost = |la: &Line, lb: &Line, a_of: &dyn Fn(usize) -> bool| -> f64 {
            pair.iter()
                .map(|&i| {
                    let l = if a_of(i) { la } else { lb };
                    (el[i] - l.elevation_at(x[i])).abs()
                })
                .sum()
        };
        let now = cost(&a, &b, &|i| owner[i] == k);
        let swapped = |i: usize| (owner[i] == k) != (x[i] > xc);
        let fit = |side: bool| -> Option<Line> {
            let m: Vec<usize> = pair
                .iter()
                .filter(|&&i| swapped(i) == side)
                .map(|&i| voters[i])
                .collect();
            fit_ring(points, &m, None).map(|f| Line::of(&f))
        };
        let (Some(na), Some(nb)) = (fit(true), fit(false)) else {
            continue;
        };
        if cost(&na, &nb, &swapped) < 0.5 * now {
            let mut out = sorted.clone();
            out[k] = na;
            out[k + 1] = nb;
            return Some(out);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_series_is_asin_where_it_is_used() {
        for k in -300..=300 {
            let u = k as f64 / 1000.0;
            assert!((asin_small(u) - asin(u)).abs() < 1e-7, "{u}");
        }
        assert_eq!(asin_small(0.5), asin(0.5));
    }
}
