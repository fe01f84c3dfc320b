//! How far each demonstration lies from the others: its DTW distance to the
//! time-aligned mean of the set, and a robust outlier score over those
//! distances (beyond the paper, which assumes every demonstration is good).
//!
//! - The mean is taken over the demonstrations as [`crate::align()`] maps them
//!   onto the common phase grid, exactly as training sees them.
//! - Each demonstration (resampled as the alignment does) is matched to that
//!   mean by the same windowed DTW; its distance is the root mean square of
//!   the matched point-to-point distances along the warping path, in metres.
//! - The score is the modified z-score of Iglewicz and Hoaglin,
//!   `0.6745 (d - median) / MAD`, over the distances; a demonstration whose
//!   score exceeds [`OUTLIER_SCORE`] (3.5) is an outlier. With fewer than
//!   [`MIN_DEMONSTRATIONS_FOR_OUTLIERS`] demonstrations nothing is.
use crate::align::{AlignConfig, dtw, resample};
use crate::{Demonstration, LearnError};
use serde::{Deserialize, Serialize};

/// Modified z-score above which a demonstration is an outlier (Iglewicz and
/// Hoaglin's recommendation).
pub const OUTLIER_SCORE: f64 = 3.5;

/// Fewest demonstrations among which one can be an outlier: with one or two
/// there is no majority to differ from.
pub const MIN_DEMONSTRATIONS_FOR_OUTLIERS: usize = 3;

/// Smallest spread (metres) the score divides by. Demonstrations that agree
/// closely would otherwise have a MAD of (nearly) zero, and any difference at
/// all, even rounding, would score as an outlier. With this floor a
/// demonstration is flagged only if it lies more than about 5 mm
/// (3.5 / 0.6745 x 1 mm) farther from the mean than the median one, whatever
/// the spread of the others.
pub const MIN_SPREAD: f64 = 1e-3;

/// The scale of the modified z-score: the MAD of a normal distribution is
/// 0.6745 standard deviations.
const MAD_SCALE: f64 = 0.6745;

/// What [`assess`] finds for one demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemonstrationAssessment {
    /// Demonstration id.
    pub id: String,
    /// Number of samples.
    pub samples: usize,
    /// Duration, seconds.
    pub duration: f64,
    /// Length of the path through the samples, metres.
    pub path_length: f64,
    /// DTW distance to the time-aligned mean of the set, metres (RMS over the
    /// warping path).
    pub dtw_distance: f64,
    /// Modified z-score of `dtw_distance` among the set (0 for a set of one).
    pub score: f64,
    /// Whether `score` exceeds [`OUTLIER_SCORE`] (never for fewer than
    /// [`MIN_DEMONSTRATIONS_FOR_OUTLIERS`] demonstrations).
    pub outlier: bool,
}

/// Length of the polyline through the samples of `d`, metres.
pub fn path_length(d: &Demonstration) -> f64 {
    (1..d.len())
        .map(|i| {
            let (a, b) = (d.position(i - 1), d.position(i));
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum()
}

/// DTW distance of every demonstration to the time-aligned mean of the set,
/// metres, in the order given.
///
/// The set is aligned with [`crate::align()`] and `config` (as training does);
/// the mean at phase `j` is the average of the aligned positions at `j`. Each
/// demonstration, resampled at `config.resample_points` instants, is matched
/// to the mean by [`dtw`] in the same Sakoe-Chiba band; the distance is
/// `sqrt(cost / L)`, with `cost` the sum of squared distances along the
/// warping path and `L` its length: the RMS distance between matched points.
pub fn distances_to_mean(
    demos: &[Demonstration],
    config: &AlignConfig,
) -> Result<Vec<f64>, LearnError> {
    let aligned = crate::align(demos, config)?;
    let (n, dim) = (aligned.points_per_demo, aligned.dim);
    let m = demos.len() as f64;
    let mut mean = vec![0.0; n * dim];
    for (r, row) in aligned.rows.iter().enumerate() {
        let j = r % n;
        for c in 0..dim {
            mean[j * dim + c] += row[1 + c] / m;
        }
    }
    let band = ((config.window * n as f64).ceil() as usize).max(1);
    Ok(demos
        .iter()
        .map(|d| {
            let (cost, path) = dtw(&mean, &resample(d, n), n, dim, band);
            (cost.max(0.0) / path.len() as f64).sqrt()
        })
        .collect())
}

/// The median of `v` (NaN for an empty slice).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// Modified z-scores (Iglewicz and Hoaglin) of `distances`:
/// `0.6745 (d - median) / max(MAD, MIN_SPREAD)`, with the MAD the median of
/// `|d - median|`. Signed: a demonstration closer to the mean than the median
/// one scores below 0. The floor [`MIN_SPREAD`] keeps near-identical sets
/// from flagging rounding-level differences.
pub fn robust_scores(distances: &[f64]) -> Vec<f64> {
    if distances.is_empty() {
        return vec![];
    }
    let med = median(distances);
    let dev: Vec<f64> = distances.iter().map(|d| (d - med).abs()).collect();
    let mad = median(&dev).max(MIN_SPREAD);
    distances
        .iter()
        .map(|d| MAD_SCALE * (d - med) / mad)
        .collect()
}

/// Whether each score marks an outlier: above [`OUTLIER_SCORE`], and only
/// among at least [`MIN_DEMONSTRATIONS_FOR_OUTLIERS`] demonstrations.
pub fn outliers(scores: &[f64]) -> Vec<bool> {
    let enough = scores.len() >= MIN_DEMONSTRATIONS_FOR_OUTLIERS;
    scores
        .iter()
        .map(|s| enough && *s > OUTLIER_SCORE)
        .collect()
}

/// Samples, duration, path length, DTW distance to the mean, score and
/// outlier flag of every demonstration of a set, in the order given.
/// Errors as [`crate::align()`] (an empty set, mixed dimensions, bad options).
pub fn assess(
    demos: &[Demonstration],
    config: &AlignConfig,
) -> Result<Vec<DemonstrationAssessment>, LearnError> {
    let distances = distances_to_mean(demos, config)?;
    let scores = robust_scores(&distances);
    let flags = outliers(&scores);
    Ok(demos
        .iter()
        .zip(distances.iter().zip(scores.iter().zip(flags)))
        .map(|(d, (&dist, (&score, outlier)))| DemonstrationAssessment {
            id: d.id().to_string(),
            samples: d.len(),
            duration: d.duration(),
            path_length: path_length(d),
            dtw_distance: dist,
            score,
            outlier,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sweep from (0, 0) to (0.2, 0.1) with a bump, sampled `n` times over
    /// `dur` seconds, shifted by `(dx, dy)` and wobbled by `wobble` metres.
    fn sweep(id: &str, n: usize, dur: f64, dx: f64, dy: f64, wobble: f64) -> Demonstration {
        let times: Vec<f64> = (0..n).map(|i| dur * i as f64 / (n - 1) as f64).collect();
        let pos = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                vec![
                    0.2 * s + dx,
                    0.1 * s
                        + 0.03 * (std::f64::consts::PI * s).sin()
                        + dy
                        + wobble * (5.0 * s).sin(),
                ]
            })
            .collect();
        Demonstration::new(id, times, pos).unwrap()
    }

    fn good_set() -> Vec<Demonstration> {
        vec![
            sweep("a", 120, 2.0, 0.0, 0.0, 0.001),
            sweep("b", 150, 2.4, 0.0, 0.0, -0.001),
            sweep("c", 100, 1.8, 0.0, 0.0, 0.0015),
            sweep("d", 130, 2.1, 0.0, 0.0, -0.0005),
        ]
    }

    #[test]
    fn path_length_of_a_straight_line_is_its_length() {
        let d = Demonstration::new(
            "l",
            vec![0.0, 1.0, 2.0, 3.0],
            vec![
                vec![0.0, 0.0],
                vec![0.03, 0.04],
                vec![0.06, 0.08],
                vec![0.09, 0.12],
            ],
        )
        .unwrap();
        assert!((path_length(&d) - 0.15).abs() < 1e-12);
    }

    #[test]
    fn identical_demonstrations_are_at_distance_zero_and_never_outliers() {
        let set: Vec<Demonstration> = (0..4)
            .map(|i| sweep(&format!("s{i}"), 100, 2.0, 0.0, 0.0, 0.0))
            .collect();
        let a = assess(&set, &AlignConfig::default()).unwrap();
        for x in &a {
            assert!(x.dtw_distance < 1e-12, "{x:?}");
            assert!(!x.outlier && x.score.abs() < 1e-6, "{x:?}");
        }
    }

    #[test]
    fn a_shift_is_measured_in_metres_against_the_mean() {
        // Two demonstrations 4 cm apart: the mean is midway, 2 cm from each
        // at every phase. DTW may slide along the sloped path to come closer
        // (never farther: the diagonal is one of the paths it weighs), and
        // the two are symmetric.
        let set = vec![
            sweep("lo", 100, 2.0, 0.0, 0.0, 0.0),
            sweep("hi", 100, 2.0, 0.0, 0.04, 0.0),
        ];
        let d = distances_to_mean(&set, &AlignConfig::default()).unwrap();
        for x in &d {
            assert!(*x > 0.015 && *x <= 0.02 + 1e-12, "{d:?}");
        }
        assert!((d[0] - d[1]).abs() < 1e-3, "{d:?}");
        // Two demonstrations: no outlier, however far apart.
        assert!(
            assess(&set, &AlignConfig::default())
                .unwrap()
                .iter()
                .all(|x| !x.outlier)
        );
    }

    #[test]
    fn a_demonstration_shifted_by_5_cm_is_the_only_outlier() {
        let mut set = good_set();
        set.push(sweep("off", 110, 2.0, 0.0, 0.05, 0.0));
        let a = assess(&set, &AlignConfig::default()).unwrap();
        let flagged: Vec<&str> = a
            .iter()
            .filter(|x| x.outlier)
            .map(|x| x.id.as_str())
            .collect();
        assert_eq!(flagged, vec!["off"], "{a:#?}");
        let off = &a[4];
        assert!(off.score > OUTLIER_SCORE);
        // The mean moved by 1 cm towards it: it is about 4 cm away, the
        // others about 1 cm.
        assert!(
            (off.dtw_distance - 0.04).abs() < 0.005,
            "{}",
            off.dtw_distance
        );
        for x in &a[..4] {
            assert!(x.dtw_distance < 0.015, "{x:?}");
            assert!(x.score < OUTLIER_SCORE, "{x:?}");
        }
        assert_eq!(off.samples, 110);
        assert!((off.duration - 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_consistent_set_has_no_outlier() {
        let a = assess(&good_set(), &AlignConfig::default()).unwrap();
        assert!(a.iter().all(|x| !x.outlier), "{a:#?}");
    }

    #[test]
    fn a_time_warp_alone_is_not_an_outlier() {
        // The same path demonstrated slowly at first: DTW absorbs the timing.
        let mut set = good_set();
        let n = 200;
        let times: Vec<f64> = (0..n).map(|i| 3.0 * i as f64 / (n - 1) as f64).collect();
        let pos = (0..n)
            .map(|i| {
                let u = i as f64 / (n - 1) as f64;
                // Within the DTW band (at most 6 % of the length off).
                let s = u + 0.06 * (std::f64::consts::PI * u).sin();
                vec![0.2 * s, 0.1 * s + 0.03 * (std::f64::consts::PI * s).sin()]
            })
            .collect();
        set.push(Demonstration::new("slow-start", times, pos).unwrap());
        let a = assess(&set, &AlignConfig::default()).unwrap();
        assert!(a.iter().all(|x| !x.outlier), "{a:#?}");
        // Compared sample by sample, without DTW, it would lie far off.
        let (p, q) = (resample(&set[4], 100), resample(&set[0], 100));
        let pointwise = (p
            .chunks(2)
            .zip(q.chunks(2))
            .map(|(u, v)| (u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2))
            .sum::<f64>()
            / 100.0)
            .sqrt();
        assert!(
            a[4].dtw_distance < 0.002 && pointwise > 4.0 * a[4].dtw_distance,
            "dtw {} pointwise {pointwise}",
            a[4].dtw_distance
        );
    }

    #[test]
    fn scores_follow_the_modified_z_score() {
        // median 1.0; |d - median| = 0.1, 0, 0.1, 0, 2.0 -> MAD 0.1.
        let s = robust_scores(&[0.9, 1.0, 1.1, 1.0, 3.0]);
        let want = [-0.6745, 0.0, 0.6745, 0.0, 0.6745 * 20.0];
        for (a, b) in s.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{s:?}");
        }
        assert_eq!(outliers(&s), vec![false, false, false, false, true]);
        // An even count: the median is the mean of the middle two.
        let s = robust_scores(&[1.0, 2.0, 3.0, 10.0]);
        // median 2.5; deviations 1.5, 0.5, 0.5, 7.5 -> MAD 1.0.
        assert!((s[3] - 0.6745 * 7.5).abs() < 1e-9, "{s:?}");
        // Fewer than three: nothing is an outlier whatever the scores.
        assert_eq!(outliers(&[0.0, 100.0]), vec![false, false]);
        assert!(robust_scores(&[]).is_empty());
        // The spread is floored at 1 mm: 3 mm farther than otherwise
        // identical demonstrations is not an outlier, 6 mm is.
        let s = robust_scores(&[0.001, 0.001, 0.001, 0.004]);
        assert!((s[3] - 0.6745 * 3.0).abs() < 1e-9, "{s:?}");
        assert_eq!(outliers(&s), vec![false; 4]);
        let s = robust_scores(&[0.001, 0.001, 0.001, 0.007]);
        assert_eq!(outliers(&s), vec![false, false, false, true]);
    }

    #[test]
    fn bad_sets_are_errors() {
        assert!(assess(&[], &AlignConfig::default()).is_err());
        let bad = AlignConfig {
            resample_points: 1,
            window: 0.1,
        };
        assert!(assess(&good_set(), &bad).is_err());
    }
}
