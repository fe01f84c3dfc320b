//! Time parameterisation of a path at the control period: a discrete
//! speed profile along the arc length that keeps every chord speed ≤ the
//! speed limit and every second difference of the positions within the
//! acceleration limit.
//!
//! The speed wanted on each segment is `rate` times the skill's nominal
//! speed there (the phase advancing at 1/duration, so that `rate` = 1
//! reproduces the demonstrated timing, `rate` = 0 stops). The limits are
//! the classic forward/backward passes of a velocity profile on a path:
//! a backward pass from rest at the goal bounds the speed at every vertex by
//! what the tangential acceleration can still brake, and each vertex that
//! turns by θ is passed no faster than a_n·dt/θ (a turn within one control
//! period) and √(a_n·ℓ/θ) (curvature θ/ℓ). The forward march changes the
//! chord speed by at most a_t·dt per period. A second difference of the
//! positions is at most the change of chord speed plus the speed times the
//! turn, so a_t = a_n = 0.475·a_max keeps it below 0.95·a_max.
use super::Limits;
use super::path::Path;
use crate::geometry::V3;

/// One control tick of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sample {
    /// Execution clock, seconds.
    pub(crate) t: f64,
    /// Phase of the skill at this tick.
    pub(crate) s: f64,
    /// Position.
    pub(crate) p: V3,
}

/// What to parameterise.
pub(crate) struct Timing<'a> {
    /// The path.
    pub(crate) path: &'a Path,
    /// The skill's duration: phase rate 1/duration is the nominal timing.
    pub(crate) duration: f64,
    /// Multiple of the nominal speed wanted (0 = stop and hold).
    pub(crate) rate: f64,
    /// Speed wanted at least where the nominal speed is lower (e.g. where
    /// the demonstrations start from rest), at `rate` = 1, m/s.
    pub(crate) floor: f64,
    /// Limits.
    pub(crate) limits: &'a Limits,
}

/// Longest plan produced, seconds.
const MAX_PLAN_S: f64 = 600.0;

impl Timing<'_> {
    fn accel(&self) -> f64 {
        0.475 * self.limits.max_acceleration
    }

    /// Speed wanted on each segment.
    fn segment_limits(&self) -> Vec<f64> {
        let path = self.path;
        let vmax = self.limits.max_speed;
        (0..path.segments())
            .map(|j| {
                let len = path.ell[j + 1] - path.ell[j];
                let ds = path.s[j + 1] - path.s[j];
                let nominal = if ds > 0.0 {
                    len / (ds * self.duration)
                } else {
                    0.0
                };
                (self.rate * nominal.max(self.floor)).min(vmax)
            })
            .collect()
    }

    /// Speed bound at every vertex (turns, segment limits, braking to rest at the end).
    fn vertex_limits(&self, seg: &[f64]) -> Vec<f64> {
        let path = self.path;
        let m = path.segments();
        let a = self.accel();
        let dt = self.limits.control_period;
        let mut dir = vec![V3::zeros(); m];
        let mut last = V3::zeros();
        for j in 0..m {
            let d = path.p[j + 1] - path.p[j];
            let n = d.norm();
            if n > 1e-12 {
                last = d / n;
            }
            dir[j] = last;
        }
        let mut vb = vec![0.0; m + 1];
        for j in (0..m).rev() {
            let len = path.ell[j + 1] - path.ell[j];
            let mut v = (vb[j + 1] * vb[j + 1] + 2.0 * a * len).sqrt();
            v = v.min(seg[j]);
            if j > 0 {
                v = v.min(seg[j - 1]);
                let c = dir[j - 1].dot(&dir[j]).clamp(-1.0, 1.0);
                let theta = c.acos();
                if theta > 1e-9 {
                    let lavg = 0.5 * (len + path.ell[j] - path.ell[j - 1]);
                    v = v
                        .min(a * dt / theta)
                        .min((a * lavg.max(1e-9) / theta).sqrt());
                }
            }
            vb[j] = v;
        }
        vb
    }

    /// The plan from arc length `l0` at chord speed `v0` and time `t0`:
    /// samples every control period, the first at (t0, l0). With `rate` > 0
    /// it ends at rest at the path's end; with `rate` = 0 it brakes, then
    /// holds until `t0 + hold`.
    pub(crate) fn parameterize(&self, l0: f64, v0: f64, t0: f64, hold: f64) -> Vec<Sample> {
        let path = self.path;
        let dt = self.limits.control_period;
        let a = self.accel();
        let seg = self.segment_limits();
        let vb = self.vertex_limits(&seg);
        let total = path.length();
        let mut l = l0.clamp(0.0, total);
        let mut v = v0.max(0.0);
        let mut k = 0usize;
        let (p0, s0) = path.at_length(l);
        let mut out = vec![Sample {
            t: t0,
            s: s0,
            p: p0,
        }];
        let max_k = (MAX_PLAN_S / dt) as usize;
        while k < max_k {
            let stopped = v <= 1e-12;
            if self.rate <= 0.0 && stopped {
                break;
            }
            if l >= total - 1e-12 && v <= a * dt {
                break;
            }
            let allow = if path.segments() == 0 {
                0.0
            } else {
                let j = path.segment_of_length(l);
                let to_vertex = (path.ell[j + 1] - l).max(0.0);
                let ad = a * dt;
                let brake = -ad + (ad * ad + vb[j + 1] * vb[j + 1] + 2.0 * a * to_vertex).sqrt();
                seg[j].min(brake)
            };
            let vn = (v + a * dt).min(allow).max(v - a * dt).max(0.0);
            let ln = (l + vn * dt).min(total);
            k += 1;
            let (p, s) = path.at_length(ln);
            out.push(Sample {
                t: t0 + k as f64 * dt,
                s,
                p,
            });
            v = (ln - l) / dt;
            l = ln;
        }
        let last = *out.last().unwrap_or(&out[0]);
        while self.rate <= 0.0 && (k as f64) * dt < hold && k < max_k {
            k += 1;
            out.push(Sample {
                t: t0 + k as f64 * dt,
                ..last
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lim() -> Limits {
        Limits {
            max_speed: 0.1,
            max_acceleration: 1.0,
            control_period: 0.01,
            horizon: 2.0,
        }
    }

    fn arc(n: usize) -> Path {
        // a quarter circle of radius 0.1, then a straight line
        let s: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
        let p = s
            .iter()
            .map(|&x| {
                if x < 0.5 {
                    let a = x * std::f64::consts::PI;
                    V3::new(0.1 * a.sin(), 0.1 - 0.1 * a.cos(), 0.0)
                } else {
                    V3::new(0.1 + (x - 0.5) * 0.2, 0.1, 0.0)
                }
            })
            .collect();
        Path::new(s, p)
    }

    fn peaks(x: &[Sample], dt: f64) -> (f64, f64) {
        let v = x
            .windows(2)
            .map(|w| (w[1].p - w[0].p).norm() / dt)
            .fold(0.0, f64::max);
        let a = x
            .windows(3)
            .map(|w| (w[2].p - 2.0 * w[1].p + w[0].p).norm() / (dt * dt))
            .fold(0.0, f64::max);
        (v, a)
    }

    #[test]
    fn reaches_the_end_at_rest_within_the_limits() {
        let path = arc(201);
        let l = lim();
        for rate in [1.0, 0.5, 3.0] {
            let tm = Timing {
                path: &path,
                duration: 4.0,
                rate,
                floor: 0.01,
                limits: &l,
            };
            let x = tm.parameterize(0.0, 0.0, 1.0, 0.0);
            assert_eq!(x[0].t, 1.0);
            assert!((x.last().unwrap().p - path.end()).norm() < 1e-12);
            let (v, a) = peaks(&x, l.control_period);
            assert!(v <= l.max_speed + 1e-12, "rate {rate}: speed {v}");
            assert!(a <= l.max_acceleration, "rate {rate}: acceleration {a}");
            // the phase never goes back
            assert!(x.windows(2).all(|w| w[1].s >= w[0].s));
        }
    }

    #[test]
    fn rate_zero_brakes_from_speed_then_holds() {
        let path = arc(201);
        let l = lim();
        let tm = Timing {
            path: &path,
            duration: 4.0,
            rate: 0.0,
            floor: 0.01,
            limits: &l,
        };
        let x = tm.parameterize(0.05, 0.08, 0.0, 1.0);
        let (_, a) = peaks(&x, l.control_period);
        assert!(a <= l.max_acceleration, "{a}");
        let n = x.len();
        assert!(x[n - 1].t >= 1.0 - 1e-9);
        assert_eq!(x[n - 1].p, x[n - 2].p);
        // braking distance ≈ v²/2a_t
        let at = 0.475;
        let travelled = path.ell_at(x[n - 1].s) - 0.05;
        assert!(travelled < 0.08 * 0.08 / (2.0 * at) + 0.002, "{travelled}");
    }
}
