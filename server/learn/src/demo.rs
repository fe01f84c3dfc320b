//! Demonstrations: validated task-space time series (paper sec. 5.1).
use crate::LearnError;
use serde::{Deserialize, Serialize};

/// Minimum number of samples in one demonstration.
pub const MIN_SAMPLES: usize = 4;
/// Maximum number of demonstrations of one skill.
pub const MAX_DEMONSTRATIONS: usize = 1000;

/// One demonstration: timestamps (seconds from its start, strictly increasing)
/// and task-space positions (2-D or 3-D). Construct with [`Demonstration::new`],
/// which validates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DemonstrationRepr", into = "DemonstrationRepr")]
pub struct Demonstration {
    id: String,
    times: Vec<f64>,
    /// Row-major positions, `times.len() * dim` numbers.
    positions: Vec<f64>,
    dim: usize,
}

/// Serialised form; deserialising re-validates.
#[derive(Serialize, Deserialize)]
struct DemonstrationRepr {
    id: String,
    times: Vec<f64>,
    positions: Vec<f64>,
    dim: usize,
}

impl TryFrom<DemonstrationRepr> for Demonstration {
    type Error = LearnError;
    fn try_from(r: DemonstrationRepr) -> Result<Self, LearnError> {
        Demonstration::from_flat(r.id, r.times, &r.positions, r.dim)
    }
}

impl From<Demonstration> for DemonstrationRepr {
    fn from(d: Demonstration) -> Self {
        DemonstrationRepr {
            id: d.id,
            times: d.times,
            positions: d.positions,
            dim: d.dim,
        }
    }
}

impl Demonstration {
    /// Validates and builds a demonstration. Errors name the demonstration id,
    /// the sample index and the problem (non-finite value, time not strictly
    /// increasing, wrong dimension, too few samples).
    pub fn new(
        id: impl Into<String>,
        times: Vec<f64>,
        positions: Vec<Vec<f64>>,
    ) -> Result<Self, LearnError> {
        let id = id.into();
        let n = times.len();
        if positions.len() != n {
            return Err(LearnError::InvalidDemonstration {
                demo: id,
                problem: format!(
                    "{n} timestamps but {} positions; give one position per timestamp",
                    positions.len()
                ),
            });
        }
        check_count(&id, n)?;
        let dim = positions[0].len();
        if dim != 2 && dim != 3 {
            return Err(LearnError::InvalidSample {
                demo: id,
                index: 0,
                problem: format!(
                    "position has {dim} coordinates; task space is 2-D (x, y) or 3-D (x, y, z)"
                ),
            });
        }
        let mut flat = Vec::with_capacity(n * dim);
        for (i, (t, p)) in times.iter().zip(&positions).enumerate() {
            if p.len() != dim {
                return Err(LearnError::InvalidSample {
                    demo: id,
                    index: i,
                    problem: format!("position has {} coordinates, sample 0 has {dim}", p.len()),
                });
            }
            check_sample(&id, i, *t, i.checked_sub(1).map(|j| times[j]), p)?;
            flat.extend_from_slice(p);
        }
        Ok(Self {
            id,
            times,
            positions: flat,
            dim,
        })
    }
    /// Builds from rows `[t, x, y(, z)]` (the scenario / CSV layout).
    pub fn from_rows(id: impl Into<String>, rows: &[Vec<f64>]) -> Result<Self, LearnError> {
        let id = id.into();
        if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() < 2) {
            return Err(LearnError::InvalidSample {
                demo: id,
                index: i,
                problem: format!(
                    "row has {} values; expected [t, x, y] or [t, x, y, z]",
                    r.len()
                ),
            });
        }
        let times = rows.iter().map(|r| r[0]).collect();
        let positions = rows.iter().map(|r| r[1..].to_vec()).collect();
        Self::new(id, times, positions)
    }
    /// Rows `[(t - t0) / T, x, y(, z)]`: time normalised by this demonstration's
    /// own duration, no alignment (the layout of the `lfd bench` "fit" workload).
    pub fn normalised_rows(&self) -> Vec<Vec<f64>> {
        let (t0, dur) = (self.times[0], self.duration());
        (0..self.len())
            .map(|i| {
                let mut r = Vec::with_capacity(1 + self.dim);
                r.push((self.times[i] - t0) / dur);
                r.extend_from_slice(self.position(i));
                r
            })
            .collect()
    }
    /// Validates and builds a demonstration from row-major positions
    /// (`times.len() * dim` numbers), as [`Demonstration::positions`] gives
    /// them. Same checks as [`Demonstration::new`].
    pub fn from_flat(
        id: impl Into<String>,
        times: Vec<f64>,
        positions: &[f64],
        dim: usize,
    ) -> Result<Self, LearnError> {
        let id = id.into();
        if dim == 0 || positions.len() != times.len() * dim {
            return Err(LearnError::InvalidDemonstration {
                demo: id,
                problem: format!(
                    "{} coordinates do not make {} samples of dimension {dim}",
                    positions.len(),
                    times.len(),
                ),
            });
        }
        let pos = positions.chunks(dim).map(|c| c.to_vec()).collect();
        Demonstration::new(id, times, pos)
    }
    /// Identifier.
    pub fn id(&self) -> &str {
        &self.id
    }
    /// Spatial dimension (2 or 3).
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }
    /// Whether there are no samples (never true for a validated demonstration).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
    /// Timestamps.
    pub fn times(&self) -> &[f64] {
        &self.times
    }
    /// All positions, row-major (`len() * dim()` numbers).
    pub fn positions(&self) -> &[f64] {
        &self.positions
    }
    /// Position of sample `i`.
    pub fn position(&self, i: usize) -> &[f64] {
        &self.positions[i * self.dim..(i + 1) * self.dim]
    }
    /// Duration, seconds (last minus first timestamp).
    pub fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }
}

/// The rules every sample obeys, in any space: a finite time after the
/// previous sample's, and finite values.
fn check_sample(
    id: &str,
    index: usize,
    t: f64,
    previous: Option<f64>,
    values: &[f64],
) -> Result<(), LearnError> {
    let bad = |problem: String| {
        Err(LearnError::InvalidSample {
            demo: id.to_string(),
            index,
            problem,
        })
    };
    if !t.is_finite() {
        return bad(format!("time {t} is not finite"));
    }
    if let Some(j) = values.iter().position(|v| !v.is_finite()) {
        return bad(format!("coordinate {j} is {} (not finite)", values[j]));
    }
    if let Some(prev) = previous
        && t <= prev
    {
        return bad(format!(
            "time {t} s is not after the previous sample's {prev} s; times must strictly increase"
        ));
    }
    Ok(())
}

fn check_count(id: &str, n: usize) -> Result<(), LearnError> {
    if n < MIN_SAMPLES {
        return Err(LearnError::InvalidDemonstration {
            demo: id.to_string(),
            problem: format!("{n} samples, at least {MIN_SAMPLES} are needed"),
        });
    }
    Ok(())
}

/// Checks raw samples `(t, values)` of any width (task or joint space)
/// against the rules every demonstration obeys: at least [`MIN_SAMPLES`],
/// finite times that strictly increase, finite values. [`Demonstration::new`]
/// applies the same checks, so a sample gets the same message whichever
/// space it was uploaded in.
pub fn validate_samples(id: &str, samples: &[(f64, Vec<f64>)]) -> Result<(), LearnError> {
    for (i, (t, values)) in samples.iter().enumerate() {
        check_sample(id, i, *t, i.checked_sub(1).map(|j| samples[j].0), values)?;
    }
    check_count(id, samples.len())
}

/// Validates a set of demonstrations: at least one, at most
/// [`MAX_DEMONSTRATIONS`], all of the same dimension.
pub fn validate_set(demos: &[Demonstration]) -> Result<usize, LearnError> {
    if demos.is_empty() {
        return Err(LearnError::InvalidDemonstrationSet(
            "no demonstrations; upload at least one".into(),
        ));
    }
    if demos.len() > MAX_DEMONSTRATIONS {
        return Err(LearnError::InvalidDemonstrationSet(format!(
            "{} demonstrations exceed the limit of {MAX_DEMONSTRATIONS}; train on fewer",
            demos.len()
        )));
    }
    let dim = demos[0].dim();
    if let Some(d) = demos.iter().find(|d| d.dim() != dim) {
        return Err(LearnError::InvalidDemonstrationSet(format!(
            "demonstration {} is {}-D but demonstration {} is {dim}-D; all must have the same dimension",
            d.id(),
            d.dim(),
            demos[0].id()
        )));
    }
    Ok(dim)
}

/// Rows `[t/T, x, y(, z)]` of every demonstration stacked, no alignment: the
/// input of the `lfd bench` "fit" workload (see [`Demonstration::normalised_rows`]).
pub fn benchmark_rows(demos: &[Demonstration]) -> Vec<Vec<f64>> {
    demos.iter().flat_map(|d| d.normalised_rows()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pos(n: usize) -> Vec<Vec<f64>> {
        (0..n).map(|i| vec![i as f64, 0.5 * i as f64]).collect()
    }

    #[test]
    fn valid_demo_builds() {
        let d = Demonstration::new("a", vec![0.0, 0.1, 0.2, 0.4], pos(4)).unwrap();
        assert_eq!((d.dim(), d.len()), (2, 4));
        assert_eq!(d.position(3), &[3.0, 1.5]);
        assert!((d.duration() - 0.4).abs() < 1e-15);
        let r = d.normalised_rows();
        assert_eq!(r[0][0], 0.0);
        assert_eq!(r[3][0], 1.0);
        assert!((r[1][0] - 0.25).abs() < 1e-15);
    }

    #[test]
    fn errors_name_demo_sample_and_problem() {
        let e = Demonstration::new("d7", vec![0.0, 0.1, 0.1, 0.3], pos(4)).unwrap_err();
        assert!(
            matches!(&e, LearnError::InvalidSample { demo, index: 2, .. } if demo == "d7"),
            "{e}"
        );
        assert!(e.to_string().contains("strictly increase"), "{e}");

        let mut p = pos(4);
        p[1][1] = f64::NAN;
        let e = Demonstration::new("d", vec![0.0, 0.1, 0.2, 0.3], p).unwrap_err();
        assert!(
            matches!(e, LearnError::InvalidSample { index: 1, .. }),
            "{e}"
        );

        let e = Demonstration::new("d", vec![0.0, f64::INFINITY, 0.2, 0.3], pos(4)).unwrap_err();
        assert!(
            matches!(e, LearnError::InvalidSample { index: 1, .. }),
            "{e}"
        );

        let mut p = pos(4);
        p[2].push(1.0);
        let e = Demonstration::new("d", vec![0.0, 0.1, 0.2, 0.3], p).unwrap_err();
        assert!(
            matches!(e, LearnError::InvalidSample { index: 2, .. }),
            "{e}"
        );

        let e = Demonstration::new("d", vec![0.0, 0.1, 0.2], pos(3)).unwrap_err();
        assert!(e.to_string().contains("at least 4"), "{e}");

        let e = Demonstration::new("d", vec![0.0, 0.1, 0.2, 0.3], vec![vec![1.0]; 4]).unwrap_err();
        assert!(e.to_string().contains("2-D"), "{e}");

        let e = Demonstration::new("d", vec![0.0, 0.1, 0.2, 0.3], pos(5)).unwrap_err();
        assert!(matches!(e, LearnError::InvalidDemonstration { .. }), "{e}");
    }

    #[test]
    fn set_validation() {
        assert!(validate_set(&[]).is_err());
        let a = Demonstration::new("a", vec![0.0, 0.1, 0.2, 0.3], pos(4)).unwrap();
        let b = Demonstration::new("b", vec![0.0, 0.1, 0.2, 0.3], vec![vec![0.0, 0.0, 0.0]; 4])
            .unwrap();
        assert_eq!(validate_set(std::slice::from_ref(&a)).unwrap(), 2);
        let e = validate_set(&[a.clone(), b]).unwrap_err();
        assert!(e.to_string().contains("demonstration b is 3-D"), "{e}");
        let many = vec![a; MAX_DEMONSTRATIONS + 1];
        assert!(validate_set(&many).is_err());
    }

    #[test]
    fn serde_revalidates() {
        let a = Demonstration::new("a", vec![0.0, 0.1, 0.2, 0.3], pos(4)).unwrap();
        let s = serde_json::to_string(&a).unwrap();
        assert_eq!(serde_json::from_str::<Demonstration>(&s).unwrap(), a);
        let bad = s.replace("0.2", "0.05");
        assert!(serde_json::from_str::<Demonstration>(&bad).is_err());
    }
}
