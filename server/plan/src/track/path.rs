//! The path the robot follows: a polyline whose vertices carry the skill's
//! phase s ∈ [0, 1], so that a re-planned path can be spliced in at the
//! phase the robot has reached.
use crate::geometry::V3;

/// Polyline with a phase and a cumulative arc length at every vertex.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Path {
    /// Phases, non-decreasing.
    pub(crate) s: Vec<f64>,
    /// Vertices.
    pub(crate) p: Vec<V3>,
    /// Arc length from the first vertex.
    pub(crate) ell: Vec<f64>,
}

/// Quintic smoothstep w(u) = 10u³ − 15u⁴ + 6u⁵ on [0, 1]: w, w′ and w″ are
/// 0 at u = 0 and w = 1, w′ = w″ = 0 at u = 1.
pub(crate) fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (u * (u * 6.0 - 15.0) + 10.0)
}

/// Largest |w″| of [`smoothstep`]: 10/√3.
pub(crate) const SMOOTHSTEP_MAX_CURVATURE: f64 = 5.773_502_691_896_258;

impl Path {
    /// A path through `p` at phases `s` (same length, at least one vertex).
    pub(crate) fn new(s: Vec<f64>, p: Vec<V3>) -> Self {
        debug_assert!(!p.is_empty() && s.len() == p.len());
        let mut ell = Vec::with_capacity(p.len());
        let mut acc = 0.0;
        for j in 0..p.len() {
            if j > 0 {
                acc += (p[j] - p[j - 1]).norm();
            }
            ell.push(acc);
        }
        Self { s, p, ell }
    }

    /// Total arc length.
    pub(crate) fn length(&self) -> f64 {
        *self.ell.last().unwrap_or(&0.0)
    }

    /// Number of segments.
    pub(crate) fn segments(&self) -> usize {
        self.p.len().saturating_sub(1)
    }

    /// The last vertex.
    pub(crate) fn end(&self) -> V3 {
        self.p[self.p.len() - 1]
    }

    /// Segment j with s_j ≤ s ≤ s_{j+1} (clamped to the ends).
    fn segment_of_phase(&self, s: f64) -> usize {
        let n = self.segments();
        if n == 0 {
            return 0;
        }
        let j = self.s.partition_point(|&x| x <= s);
        j.saturating_sub(1).min(n - 1)
    }

    /// Segment j with ℓ_j ≤ l ≤ ℓ_{j+1} (clamped), skipping empty segments.
    pub(crate) fn segment_of_length(&self, l: f64) -> usize {
        let n = self.segments();
        if n == 0 {
            return 0;
        }
        let j = self.ell.partition_point(|&x| x <= l);
        j.saturating_sub(1).min(n - 1)
    }

    /// Position at phase `s` (linear between vertices, clamped).
    pub(crate) fn at_phase(&self, s: f64) -> V3 {
        if self.segments() == 0 {
            return self.p[0];
        }
        let j = self.segment_of_phase(s);
        let ds = self.s[j + 1] - self.s[j];
        let u = if ds > 0.0 {
            ((s - self.s[j]) / ds).clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.p[j] + (self.p[j + 1] - self.p[j]) * u
    }

    /// Arc length at phase `s` (clamped).
    pub(crate) fn ell_at(&self, s: f64) -> f64 {
        if self.segments() == 0 {
            return 0.0;
        }
        let j = self.segment_of_phase(s);
        let ds = self.s[j + 1] - self.s[j];
        let u = if ds > 0.0 {
            ((s - self.s[j]) / ds).clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.ell[j] + (self.ell[j + 1] - self.ell[j]) * u
    }

    /// Position and phase at arc length `l` (clamped).
    pub(crate) fn at_length(&self, l: f64) -> (V3, f64) {
        if self.segments() == 0 {
            return (self.p[0], self.s[0]);
        }
        let j = self.segment_of_length(l);
        let dl = self.ell[j + 1] - self.ell[j];
        let u = if dl > 0.0 {
            ((l - self.ell[j]) / dl).clamp(0.0, 1.0)
        } else {
            1.0
        };
        (
            self.p[j] + (self.p[j + 1] - self.p[j]) * u,
            self.s[j] + (self.s[j + 1] - self.s[j]) * u,
        )
    }

    /// The part of the path from phase `s0` on, starting exactly at
    /// `at_phase(s0)`.
    pub(crate) fn tail_from(&self, s0: f64) -> Path {
        let first = self.at_phase(s0);
        let mut s = vec![s0];
        let mut p = vec![first];
        for j in 0..self.p.len() {
            if self.s[j] > s0 {
                s.push(self.s[j]);
                p.push(self.p[j]);
            }
        }
        Path::new(s, p)
    }

    /// Splice: from phase `s0` on, x(s) = old(s) + w((s − s0)/window)·(new(s) − old(s))
    /// at the vertices of `new` (w: [`smoothstep`]). The result starts at
    /// `old.at_phase(s0)` with old's tangent (w′(0) = 0) and is `new` from
    /// s0 + window on.
    pub(crate) fn blend(old: &Path, new: &Path, s0: f64, window: f64) -> Path {
        let mut s = vec![s0];
        let mut p = vec![old.at_phase(s0)];
        for j in 0..new.p.len() {
            let sj = new.s[j];
            if sj > s0 {
                let w = if window > 0.0 {
                    smoothstep((sj - s0) / window)
                } else {
                    1.0
                };
                let o = old.at_phase(sj);
                s.push(sj);
                p.push(o + (new.p[j] - o) * w);
            }
        }
        Path::new(s, p)
    }

    /// Largest distance between `self` and `other` at the vertices of
    /// `other` with phase in [s0, s1].
    pub(crate) fn max_gap(&self, other: &Path, s0: f64, s1: f64) -> f64 {
        let mut g: f64 = (self.at_phase(s0) - other.at_phase(s0)).norm();
        for j in 0..other.p.len() {
            if other.s[j] >= s0 && other.s[j] <= s1 {
                g = g.max((self.at_phase(other.s[j]) - other.p[j]).norm());
            }
        }
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, bend: f64) -> Path {
        let s: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
        let p = s
            .iter()
            .map(|&x| V3::new(x, bend * (std::f64::consts::PI * x).sin(), 0.0))
            .collect();
        Path::new(s, p)
    }

    #[test]
    fn phase_and_length_lookups_agree() {
        let a = line(11, 0.0);
        assert!((a.length() - 1.0).abs() < 1e-12);
        assert!((a.at_phase(0.35).x - 0.35).abs() < 1e-12);
        let (p, s) = a.at_length(0.72);
        assert!((p.x - 0.72).abs() < 1e-12 && (s - 0.72).abs() < 1e-12);
        assert_eq!(a.at_phase(-1.0), a.p[0]);
        assert_eq!(a.at_phase(2.0), a.end());
        let b = a.tail_from(0.33);
        assert!((b.p[0].x - 0.33).abs() < 1e-12 && b.end() == a.end());
    }

    #[test]
    fn blend_starts_on_old_with_its_tangent_and_ends_on_new() {
        let old = line(201, 0.0);
        let new = line(201, 0.05);
        let s0 = 0.3;
        let b = Path::blend(&old, &new, s0, 0.2);
        // position at the splice: exactly the old path's
        assert_eq!(b.p[0], old.at_phase(s0));
        // tangent: the first chord (u = 0.025 of the window) turns by O(u²)
        let d = (b.p[1] - b.p[0]).normalize();
        assert!(d.y.abs() < 2e-3, "{d}");
        // beyond the window: exactly the new path
        for j in 0..b.p.len() {
            if b.s[j] >= s0 + 0.2 {
                assert!((b.p[j] - new.at_phase(b.s[j])).norm() < 1e-12);
            }
        }
        assert!(old.max_gap(&new, 0.4, 0.6) > 0.04);
    }

    #[test]
    fn smoothstep_ends() {
        assert_eq!(smoothstep(0.0), 0.0);
        assert_eq!(smoothstep(1.0), 1.0);
        assert!((smoothstep(0.5) - 0.5).abs() < 1e-15);
        // the largest second derivative is 10/√3
        let h = 1e-4;
        let m = (1..10_000)
            .map(|i| i as f64 / 10_000.0)
            .map(|u| {
                ((smoothstep(u + h) - 2.0 * smoothstep(u) + smoothstep(u - h)) / (h * h)).abs()
            })
            .fold(0.0, f64::max);
        assert!((m - SMOOTHSTEP_MAX_CURVATURE).abs() < 1e-3, "{m}");
    }
}
