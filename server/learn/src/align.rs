//! Resampling and DTW alignment onto a common phase in [0, 1] (the paper's
//! conclusion: "DTW was used to align the demonstrated trajectories").
use crate::{Demonstration, LearnError};
use serde::{Deserialize, Serialize};

/// Alignment options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlignConfig {
    /// Samples per demonstration after resampling.
    pub resample_points: usize,
    /// Sakoe-Chiba band half-width as a fraction of the length.
    pub window: f64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            resample_points: 100,
            window: 0.1,
        }
    }
}

/// Smallest accepted [`AlignConfig::resample_points`].
pub const MIN_RESAMPLE_POINTS: usize = 4;
/// Largest accepted [`AlignConfig::resample_points`].
pub const MAX_RESAMPLE_POINTS: usize = 10_000;

impl AlignConfig {
    /// Checks the options, saying what to change.
    pub fn validate(&self) -> Result<(), LearnError> {
        if !(MIN_RESAMPLE_POINTS..=MAX_RESAMPLE_POINTS).contains(&self.resample_points) {
            return Err(LearnError::InvalidParameter {
                name: "resample_points",
                problem: format!(
                    "{} is outside {MIN_RESAMPLE_POINTS}..={MAX_RESAMPLE_POINTS}; 100 is a good default",
                    self.resample_points
                ),
            });
        }
        if !(self.window.is_finite() && self.window > 0.0 && self.window <= 1.0) {
            return Err(LearnError::InvalidParameter {
                name: "window",
                problem: format!(
                    "{} must be in (0, 1] (fraction of the length; 0.1 is a good default)",
                    self.window
                ),
            });
        }
        let band = (self.window * self.resample_points as f64).ceil();
        let cells = (2.0 * band + 1.0) * self.resample_points as f64;
        if cells > MAX_DTW_CELLS as f64 {
            return Err(LearnError::InvalidParameter {
                name: "window",
                problem: format!(
                    "resample_points {} with window {} needs {cells:.0} DTW cells (limit {MAX_DTW_CELLS}); lower either",
                    self.resample_points, self.window
                ),
            });
        }
        Ok(())
    }
}

/// Largest DTW table (band cells x samples) accepted, about 80 MB.
pub const MAX_DTW_CELLS: usize = 10_000_000;

/// Demonstrations mapped onto a common phase.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedData {
    /// Rows `[phase, x, y(, z)]`, all demonstrations stacked.
    pub rows: Vec<Vec<f64>>,
    /// Spatial dimension.
    pub dim: usize,
    /// Mean duration of the demonstrations, seconds (phase 1 maps to this time).
    pub duration: f64,
    /// Mean start position.
    pub start: Vec<f64>,
    /// Mean goal position.
    pub goal: Vec<f64>,
    /// Rows per demonstration (= `resample_points`); demonstration `i` owns
    /// rows `i * points_per_demo .. (i + 1) * points_per_demo`, at phases
    /// `j / (points_per_demo - 1)`.
    pub points_per_demo: usize,
    /// Index of the reference demonstration (median duration).
    pub reference: usize,
    /// DTW cost (sum of squared distances along the warping path) of each
    /// demonstration against the reference.
    pub dtw_costs: Vec<f64>,
}

/// Resamples every demonstration, aligns all to a reference with windowed DTW
/// and maps them onto phase in [0, 1].
///
/// 1. Each demonstration is resampled at `resample_points` instants evenly
///    spaced over its own duration (linear interpolation).
/// 2. The reference is the demonstration of median duration (lowest index on
///    ties).
/// 3. Every demonstration is aligned to the reference by DTW over squared
///    Euclidean position distance, constrained to a Sakoe-Chiba band of
///    half-width `ceil(window * resample_points)` samples.
/// 4. Reference sample `j` defines phase `j / (N - 1)`; the demonstration's
///    position at that phase is the mean of its samples the warping path
///    matched to `j`. Each demonstration thus yields exactly N rows
///    `[phase, x, y(, z)]` on the same phase grid.
pub fn align(demos: &[Demonstration], config: &AlignConfig) -> Result<AlignedData, LearnError> {
    let dim = crate::demo::validate_set(demos)?;
    config.validate()?;
    let n = config.resample_points;
    let res: Vec<Vec<f64>> = demos.iter().map(|d| resample(d, n)).collect();
    let mut order: Vec<usize> = (0..demos.len()).collect();
    order.sort_by(|&a, &b| {
        demos[a]
            .duration()
            .total_cmp(&demos[b].duration())
            .then(a.cmp(&b))
    });
    let reference = order[(order.len() - 1) / 2];
    let band = ((config.window * n as f64).ceil() as usize).max(1);
    let mut rows = Vec::with_capacity(n * demos.len());
    let mut dtw_costs = Vec::with_capacity(demos.len());
    let mut acc = vec![0.0; n * dim];
    let mut cnt = vec![0usize; n];
    for (di, r) in res.iter().enumerate() {
        acc.iter_mut().for_each(|v| *v = 0.0);
        cnt.iter_mut().for_each(|v| *v = 0);
        if di == reference {
            acc.copy_from_slice(r);
            cnt.iter_mut().for_each(|v| *v = 1);
            dtw_costs.push(0.0);
        } else {
            let (cost, path) = dtw(&res[reference], r, n, dim, band);
            dtw_costs.push(cost);
            for (j, i) in path {
                cnt[j] += 1;
                for c in 0..dim {
                    acc[j * dim + c] += r[i * dim + c];
                }
            }
        }
        for j in 0..n {
            let mut row = Vec::with_capacity(1 + dim);
            row.push(j as f64 / (n - 1) as f64);
            row.extend((0..dim).map(|c| acc[j * dim + c] / cnt[j] as f64));
            rows.push(row);
        }
    }
    let m = demos.len() as f64;
    let duration = demos.iter().map(|d| d.duration()).sum::<f64>() / m;
    let start = (0..dim)
        .map(|c| demos.iter().map(|d| d.position(0)[c]).sum::<f64>() / m)
        .collect();
    let goal = (0..dim)
        .map(|c| {
            demos
                .iter()
                .map(|d| d.position(d.len() - 1)[c])
                .sum::<f64>()
                / m
        })
        .collect();
    Ok(AlignedData {
        rows,
        dim,
        duration,
        start,
        goal,
        points_per_demo: n,
        reference,
        dtw_costs,
    })
}

/// Resamples positions at `n` instants evenly spaced over the demonstration's
/// duration by linear interpolation; flat `n * dim`.
pub fn resample(d: &Demonstration, n: usize) -> Vec<f64> {
    let dim = d.dim();
    let t = d.times();
    let (t0, t1) = (t[0], t[t.len() - 1]);
    let mut out = Vec::with_capacity(n * dim);
    let mut seg = 0;
    for j in 0..n {
        let tj = if j + 1 == n {
            t1
        } else {
            t0 + (t1 - t0) * j as f64 / (n - 1) as f64
        };
        while seg + 2 < t.len() && t[seg + 1] < tj {
            seg += 1;
        }
        let (ta, tb) = (t[seg], t[seg + 1]);
        let u = ((tj - ta) / (tb - ta)).clamp(0.0, 1.0);
        let (pa, pb) = (d.position(seg), d.position(seg + 1));
        out.extend((0..dim).map(|c| pa[c] + u * (pb[c] - pa[c])));
    }
    out
}

/// DTW between two equally long sequences (flat `n * dim`) inside a
/// Sakoe-Chiba band `|i - j| <= band`. Returns the total cost and the warping
/// path as (reference index, other index) pairs from (0, 0) to (n-1, n-1).
pub fn dtw(
    reference: &[f64],
    other: &[f64],
    n: usize,
    dim: usize,
    band: usize,
) -> (f64, Vec<(usize, usize)>) {
    let w = 2 * band + 1;
    // cell (j, i) with |i - j| <= band stored at j * w + (i + band - j).
    let idx = |j: usize, i: usize| j * w + (i + band - j);
    let mut cost = vec![f64::INFINITY; n * w];
    let dist = |j: usize, i: usize| -> f64 {
        (0..dim)
            .map(|c| (reference[j * dim + c] - other[i * dim + c]).powi(2))
            .sum()
    };
    for j in 0..n {
        let lo = j.saturating_sub(band);
        let hi = (j + band).min(n - 1);
        for i in lo..=hi {
            let d = dist(j, i);
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let mut b = f64::INFINITY;
                if j > 0 && i < j + band {
                    b = b.min(cost[idx(j - 1, i)]);
                }
                if i > 0 && j < i + band {
                    b = b.min(cost[idx(j, i - 1)]);
                }
                if i > 0 && j > 0 {
                    b = b.min(cost[idx(j - 1, i - 1)]);
                }
                b
            };
            cost[idx(j, i)] = d + best;
        }
    }
    let total = cost[idx(n - 1, n - 1)];
    // Backtrack, preferring the diagonal on ties (deterministic).
    let mut path = vec![(n - 1, n - 1)];
    let (mut j, mut i) = (n - 1, n - 1);
    while i > 0 || j > 0 {
        let diag = if i > 0 && j > 0 {
            cost[idx(j - 1, i - 1)]
        } else {
            f64::INFINITY
        };
        let up = if j > 0 && i < j + band {
            cost[idx(j - 1, i)]
        } else {
            f64::INFINITY
        };
        let left = if i > 0 && j < i + band {
            cost[idx(j, i - 1)]
        } else {
            f64::INFINITY
        };
        if diag <= up && diag <= left {
            i -= 1;
            j -= 1;
        } else if up <= left {
            j -= 1;
        } else {
            i -= 1;
        }
        path.push((j, i));
    }
    path.reverse();
    (total, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A curve sampled with time warp `w: [0,1] -> [0,1]`.
    fn warped(id: &str, n: usize, dur: f64, w: impl Fn(f64) -> f64) -> Demonstration {
        let times: Vec<f64> = (0..n).map(|i| dur * i as f64 / (n - 1) as f64).collect();
        let pos = times
            .iter()
            .map(|t| {
                let s = w(t / dur);
                vec![0.1 * s, 0.05 * (std::f64::consts::PI * s).sin()]
            })
            .collect();
        Demonstration::new(id, times, pos).unwrap()
    }

    #[test]
    fn resample_hits_endpoints_and_interpolates() {
        let d = Demonstration::new(
            "a",
            vec![0.0, 1.0, 3.0, 4.0],
            vec![
                vec![0.0, 0.0],
                vec![1.0, 2.0],
                vec![3.0, 2.0],
                vec![4.0, 0.0],
            ],
        )
        .unwrap();
        let r = resample(&d, 5);
        assert_eq!(&r[0..2], &[0.0, 0.0]);
        assert_eq!(&r[8..10], &[4.0, 0.0]);
        assert!((r[4] - 2.0).abs() < 1e-12 && (r[5] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn dtw_of_identical_sequences_is_the_diagonal() {
        let a: Vec<f64> = (0..20).map(|i| (i as f64).sin()).collect();
        let (c, path) = dtw(&a, &a, 20, 1, 3);
        assert_eq!(c, 0.0);
        assert_eq!(path, (0..20).map(|i| (i, i)).collect::<Vec<_>>());
    }

    #[test]
    fn dtw_path_respects_the_band() {
        let a: Vec<f64> = (0..50).map(|i| i as f64).collect();
        let b: Vec<f64> = (0..50)
            .map(|i| ((i as f64 / 49.0).powi(3)) * 49.0)
            .collect();
        let (_, path) = dtw(&a, &b, 50, 1, 5);
        assert!(path.iter().all(|&(j, i)| j.abs_diff(i) <= 5));
        assert_eq!(path[0], (0, 0));
        assert_eq!(*path.last().unwrap(), (49, 49));
        assert!(
            path.windows(2)
                .all(|w| w[1].0 >= w[0].0 && w[1].1 >= w[0].1)
        );
    }

    #[test]
    fn alignment_undoes_a_time_warp() {
        let demos = vec![
            warped("ref", 200, 2.0, |s| s),
            warped("slow-start", 300, 3.0, |s| s * s * 0.5 + s * 0.5),
            warped("fast", 150, 1.5, |s| s),
        ];
        let cfg = AlignConfig {
            resample_points: 100,
            window: 0.2,
        };
        let a = align(&demos, &cfg).unwrap();
        assert_eq!(a.rows.len(), 300);
        assert_eq!(a.reference, 0); // median duration 2.0
        assert!((a.duration - 6.5 / 3.0).abs() < 1e-12);
        // Aligned warped demo is close to the reference at every phase; the
        // unaligned resampling is not.
        let warped_raw = resample(&demos[1], 100);
        let (mut aligned_err, mut raw_err) = (0.0f64, 0.0f64);
        for j in 0..100 {
            let r = &a.rows[j];
            let w = &a.rows[100 + j];
            assert!(r[0] >= 0.0 && r[0] <= 1.0 && r[0] == w[0]);
            aligned_err = aligned_err.max((r[1] - w[1]).abs());
            raw_err = raw_err.max((r[1] - warped_raw[2 * j]).abs());
        }
        assert!(
            aligned_err < 0.4 * raw_err,
            "aligned {aligned_err} raw {raw_err}"
        );
        assert!(a.dtw_costs[1] > 0.0 && a.dtw_costs[0] == 0.0);
    }

    #[test]
    fn config_is_validated() {
        let d = vec![warped("a", 10, 1.0, |s| s)];
        assert!(
            align(
                &d,
                &AlignConfig {
                    resample_points: 2,
                    window: 0.1
                }
            )
            .is_err()
        );
        assert!(
            align(
                &d,
                &AlignConfig {
                    resample_points: 50,
                    window: 0.0
                }
            )
            .is_err()
        );
        assert!(
            align(
                &d,
                &AlignConfig {
                    resample_points: 50,
                    window: f64::NAN
                }
            )
            .is_err()
        );
    }
}
