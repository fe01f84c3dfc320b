//! Jerk-limited time parameterisation that keeps the skill's own timing.
//!
//! The joint path `q₀ … qₙ₋₁` comes with the skill's time stamps (the
//! demonstrated pace, stretched by the planner only around detours). The
//! trajectory is a C² cubic spline through the points, one spline per joint
//! over shared knot times:
//!
//! * **Rest to rest with zero acceleration at both ends.** A clamped cubic
//!   spline fixes only the end velocities; as in MoveIt's iterative spline
//!   parameterisation, one free knot is inserted in the middle of the first
//!   and of the last segment, and its position is solved for so that the
//!   acceleration is zero there too. So the robot starts and stops without a
//!   step in acceleration. The system stays tridiagonal (O(n) per joint).
//! * **Exact limit checks.** On a cubic piece the acceleration is linear
//!   (extremes at the knots), the jerk constant, and the velocity quadratic
//!   (extreme at the ends or where the acceleration crosses zero), so each
//!   segment's peak |velocity|, |acceleration| and |jerk| per joint are
//!   computed exactly, not sampled.
//! * **Local slowdown.** A segment's *excess* is
//!   `f = maxⱼ max(|v|/vmaxⱼ, √(|a|/amaxⱼ), ∛(|j|/jmaxⱼ))`; stretching a
//!   stretch of the motion uniformly by `c` divides each of the three terms
//!   by exactly `c`. So a segment with `f > 1` gets a speed ceiling (skill
//!   seconds per second) of `r/f`. The path speed profile under those
//!   ceilings comes from forward and backward passes in the phase plane (the
//!   speed may change only as fast as a share of the acceleration limits
//!   allows, `Δ(r²) ≤ 2 ṙmax Δs`, as in Kunz & Stilman's time-optimal path
//!   following), smoothed by a moving average in time so that the changes of
//!   speed are jerk-limited too. The spline is refitted at the new durations
//!   and the loop repeats until no segment exceeds a limit. Everything that
//!   keeps its limits keeps the skill's time stamps; nothing is made faster
//!   than the skill. After a bounded number of rounds a last uniform stretch
//!   by the largest remaining excess guarantees the limits (by the scaling
//!   law above).
//!
//! Compared with a time-optimal parameterisation (Kunz & Stilman 2012,
//! "Time-optimal trajectory generation for path following with bounded
//! acceleration and velocity"), the goal here is different: not the fastest
//! motion, but the demonstrated one wherever it is feasible.

/// Share of the URDF velocity limits a trajectory is timed for by default.
pub const DEFAULT_SPEED_RATIO: f64 = 0.3;
/// Default acceleration limit per unit of velocity limit, 1/s.
pub const DEFAULT_ACCEL_PER_VELOCITY: f64 = 2.0;
/// Default jerk limit per unit of acceleration limit, 1/s.
pub const DEFAULT_JERK_PER_ACCELERATION: f64 = 10.0;

/// Per-joint limits (all > 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Velocity, rad/s.
    pub velocity: Vec<f64>,
    /// Acceleration, rad/s².
    pub acceleration: Vec<f64>,
    /// Jerk, rad/s³.
    pub jerk: Vec<f64>,
}

impl Limits {
    /// Limits derived from the joints' velocity limits (URDF): velocity ×
    /// `speed_ratio`, acceleration = velocity × `accel_per_velocity`, jerk =
    /// acceleration × `jerk_per_acceleration`.
    pub fn scaled(
        urdf_velocity: &[f64],
        speed_ratio: f64,
        accel_per_velocity: f64,
        jerk_per_acceleration: f64,
    ) -> Self {
        let velocity: Vec<f64> = urdf_velocity.iter().map(|v| v * speed_ratio).collect();
        let acceleration: Vec<f64> = velocity.iter().map(|v| v * accel_per_velocity).collect();
        let jerk = acceleration
            .iter()
            .map(|a| a * jerk_per_acceleration)
            .collect();
        Self {
            velocity,
            acceleration,
            jerk,
        }
    }

    /// [`Limits::scaled`] with the default ratios (what the Sawyer bridge
    /// executes with unless told otherwise).
    pub fn default_for(urdf_velocity: &[f64]) -> Self {
        Self::scaled(
            urdf_velocity,
            DEFAULT_SPEED_RATIO,
            DEFAULT_ACCEL_PER_VELOCITY,
            DEFAULT_JERK_PER_ACCELERATION,
        )
    }
}

/// A timed spline: knots with positions, velocities and accelerations.
/// Between knots the trajectory is the cubic fixed by the positions and
/// velocities of its two ends (a cubic Hermite segment reproduces the spline
/// exactly).
#[derive(Debug, Clone, PartialEq)]
pub struct Timed {
    /// Knot times, seconds from the start (strictly increasing).
    pub times: Vec<f64>,
    /// Joint positions at the knots.
    pub positions: Vec<Vec<f64>>,
    /// Joint velocities at the knots.
    pub velocities: Vec<Vec<f64>>,
    /// Joint accelerations at the knots.
    pub accelerations: Vec<Vec<f64>>,
    /// For each knot, the index of the input point it is (None for the two
    /// inserted knots).
    pub source: Vec<Option<usize>>,
}

/// Settings of [`retime`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetimeOptions {
    /// Share of each joint's acceleration limit that a change of speed may
    /// use (the rest is left to the path's own curvature).
    pub speed_change_share: f64,
    /// Half-width of the moving average that smooths the speed profile,
    /// seconds (bounds the jerk of speed changes).
    pub smoothing: f64,
    /// Rounds of local slowdown before the final uniform stretch.
    pub rounds: usize,
    /// Extra slowdown on top of the excess, so that the loop converges from
    /// below the limits rather than asymptotically.
    pub slack: f64,
}

impl Default for RetimeOptions {
    fn default() -> Self {
        Self {
            speed_change_share: 0.5,
            smoothing: 0.05,
            rounds: 40,
            slack: 0.02,
        }
    }
}

/// The spline of one joint: knot values `y` and second derivatives `m`.
fn fit_joint(y_way: &[f64], h: &[f64]) -> (Vec<f64>, Vec<f64>) {
    // Knots: 0, inserted, waypoints 1..n-2, inserted, n-1.
    let n = y_way.len();
    let m = n + 1; // segments
    let mut y = Vec::with_capacity(n + 2);
    y.push(y_way[0]);
    y.push(f64::NAN);
    y.extend_from_slice(&y_way[1..n - 1]);
    y.push(f64::NAN);
    y.push(y_way[n - 1]);
    // Inserted knots: y₁ = y₀ + c₀ M₁ and y_{m−1} = y_m + c₁ M_{m−1}
    // (zero end velocities with M₀ = M_m = 0).
    let c0 = h[0] * h[0] / 6.0;
    let c1 = h[m - 1] * h[m - 1] / 6.0;
    // Unknowns M₁..M_{m−1}: index u = i − 1.
    let k = m - 1;
    let mut sub = vec![0.0; k];
    let mut diag = vec![0.0; k];
    let mut sup = vec![0.0; k];
    let mut rhs = vec![0.0; k];
    for i in 1..m {
        let u = i - 1;
        let (hl, hr) = (h[i - 1], h[i]);
        // LHS: h_{i−1} M_{i−1} + 2(h_{i−1}+h_i) M_i + h_i M_{i+1} (M₀ = M_m = 0).
        if i >= 2 {
            sub[u] += hl;
        }
        diag[u] += 2.0 * (hl + hr);
        if i < m - 1 {
            sup[u] += hr;
        }
        // RHS: 6[(y_{i+1} − y_i)/h_i − (y_i − y_{i−1})/h_{i−1}].
        for (j, coef) in [
            (i + 1, 6.0 / hr),
            (i, -6.0 / hr - 6.0 / hl),
            (i - 1, 6.0 / hl),
        ] {
            let (base, unknown, c) = if j == 1 {
                (y[0], 1, c0)
            } else if j == m - 1 {
                (y[m], m - 1, c1)
            } else {
                rhs[u] += coef * y[j];
                continue;
            };
            rhs[u] += coef * base;
            // Move coef · c · M_unknown to the left-hand side.
            let col = unknown - 1;
            let v = -coef * c;
            if col + 1 == u {
                sub[u] += v;
            } else if col == u {
                diag[u] += v;
            } else if col == u + 1 {
                sup[u] += v;
            } else {
                unreachable!("inserted knots couple only neighbouring equations");
            }
        }
    }
    let sol = thomas(&sub, &diag, &sup, &rhs);
    let mut mm = vec![0.0; m + 1];
    mm[1..m].copy_from_slice(&sol);
    y[1] = y[0] + c0 * mm[1];
    y[m - 1] = y[m] + c1 * mm[m - 1];
    (y, mm)
}

/// Tridiagonal solve (Thomas algorithm); the systems here are diagonally
/// dominant.
fn thomas(sub: &[f64], diag: &[f64], sup: &[f64], rhs: &[f64]) -> Vec<f64> {
    let n = diag.len();
    let mut c = vec![0.0; n];
    let mut d = vec![0.0; n];
    c[0] = sup[0] / diag[0];
    d[0] = rhs[0] / diag[0];
    for i in 1..n {
        let w = diag[i] - sub[i] * c[i - 1];
        c[i] = sup[i] / w;
        d[i] = (rhs[i] - sub[i] * d[i - 1]) / w;
    }
    let mut x = vec![0.0; n];
    x[n - 1] = d[n - 1];
    for i in (0..n - 1).rev() {
        x[i] = d[i] - c[i] * x[i + 1];
    }
    x
}

/// Velocity at both ends of a cubic segment from its knot values.
fn end_velocities(y0: f64, y1: f64, m0: f64, m1: f64, h: f64) -> (f64, f64) {
    let s = (y1 - y0) / h;
    (s - h * (2.0 * m0 + m1) / 6.0, s + h * (m0 + 2.0 * m1) / 6.0)
}

/// Peak |velocity|, |acceleration|, |jerk| of one cubic segment.
pub fn segment_peaks(y0: f64, y1: f64, m0: f64, m1: f64, h: f64) -> (f64, f64, f64) {
    let (v0, v1) = end_velocities(y0, y1, m0, m1, h);
    let mut v = v0.abs().max(v1.abs());
    if m0 * m1 < 0.0 {
        let x = h * m0 / (m0 - m1);
        v = v.max((v0 + m0 * x + (m1 - m0) * x * x / (2.0 * h)).abs());
    }
    (v, m0.abs().max(m1.abs()), ((m1 - m0) / h).abs())
}

/// Fits the splines of all joints for durations `h`; returns knot values
/// per joint and second derivatives per joint.
fn fit(q: &[Vec<f64>], h: &[f64]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let dof = q[0].len();
    (0..dof)
        .map(|j| {
            let col: Vec<f64> = q.iter().map(|p| p[j]).collect();
            fit_joint(&col, h)
        })
        .unzip()
}

/// Excess of every segment (see the module docs).
fn excess(y: &[Vec<f64>], mm: &[Vec<f64>], h: &[f64], lim: &Limits) -> Vec<f64> {
    (0..h.len())
        .map(|i| {
            let mut f: f64 = 0.0;
            for j in 0..y.len() {
                let (v, a, jk) = segment_peaks(y[j][i], y[j][i + 1], mm[j][i], mm[j][i + 1], h[i]);
                f = f
                    .max(v / lim.velocity[j])
                    .max((a / lim.acceleration[j]).sqrt())
                    .max((jk / lim.jerk[j]).cbrt());
            }
            f
        })
        .collect()
}

/// The path speed profile under `ceiling`: forward and backward passes bound
/// how fast the speed may change (`|dr/dt| ≤ share · minⱼ amaxⱼ / |dqⱼ/ds|`,
/// i.e. `Δ(r²) ≤ 2 ṙmax Δs` between segment centres, as in the phase-plane
/// methods), then a running minimum and a running average over
/// `smoothing` seconds bound the jerk of the speed changes without ever
/// rising above a ceiling.
fn speed_profile(
    ceiling: &[f64],
    nominal_h: &[f64],
    qs: &[Vec<f64>],
    lim: &Limits,
    opts: &RetimeOptions,
) -> Vec<f64> {
    let m = ceiling.len();
    let rate = |i: usize, k: usize| -> f64 {
        (0..lim.acceleration.len())
            .map(|j| {
                opts.speed_change_share * lim.acceleration[j] / qs[i][j].max(qs[k][j]).max(1e-9)
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut r = ceiling.to_vec();
    for i in 1..m {
        let ds = 0.5 * (nominal_h[i - 1] + nominal_h[i]);
        let up = (r[i - 1] * r[i - 1] + 2.0 * rate(i - 1, i) * ds).sqrt();
        r[i] = r[i].min(up);
    }
    for i in (0..m - 1).rev() {
        let ds = 0.5 * (nominal_h[i] + nominal_h[i + 1]);
        let up = (r[i + 1] * r[i + 1] + 2.0 * rate(i, i + 1) * ds).sqrt();
        r[i] = r[i].min(up);
    }
    // Smoothing that never rises above the profile: a running minimum over
    // ±w seconds, then a running (triangular) average over ±w. Every value
    // averaged for segment i is a minimum over a window that contains i, so
    // the result stays at or below r (and so below every ceiling).
    let mut t = vec![0.0; m];
    let mut acc = 0.0;
    for i in 0..m {
        let d = nominal_h[i] / r[i];
        t[i] = acc + 0.5 * d;
        acc += d;
    }
    let w = opts.smoothing;
    let window = |i: usize| -> (usize, usize) {
        let lo = t[..i].partition_point(|x| *x < t[i] - w);
        let hi = i + t[i..].partition_point(|x| *x <= t[i] + w);
        (lo, hi.max(i + 1))
    };
    let eroded: Vec<f64> = (0..m)
        .map(|i| {
            let (lo, hi) = window(i);
            r[lo..hi].iter().cloned().fold(f64::INFINITY, f64::min)
        })
        .collect();
    let out: Vec<f64> = (0..m)
        .map(|i| {
            let (lo, hi) = window(i);
            let (mut sw, mut sr) = (0.0, 0.0);
            for k in lo..hi {
                let wk = 1.0 - (t[k] - t[i]).abs() / (w + 1e-12);
                sw += wk.max(1e-6);
                sr += wk.max(1e-6) * eroded[k];
            }
            (sr / sw).min(r[i])
        })
        .collect();
    out
}

/// Times the joint path `q` (at least 2 points): `nominal[k]` is the skill's
/// duration of segment k (`q[k]` → `q[k+1]`); a duration ≤ 0 (no skill timing)
/// means "as fast as the limits allow". Returns the spline knots (the input
/// points plus two inserted ones) with times, velocities and accelerations.
pub fn retime(
    q: &[Vec<f64>],
    nominal: &[f64],
    lim: &Limits,
    opts: &RetimeOptions,
) -> Result<Timed, String> {
    let n = q.len();
    if n < 2 {
        return Err("a trajectory needs at least 2 points".into());
    }
    if nominal.len() != n - 1 {
        return Err(format!(
            "{} segment durations for {} points",
            nominal.len(),
            n
        ));
    }
    let dof = q[0].len();
    for (what, v) in [
        ("velocity", &lim.velocity),
        ("acceleration", &lim.acceleration),
        ("jerk", &lim.jerk),
    ] {
        if v.len() != dof || v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(format!(
                "{what} limits must be {dof} finite numbers > 0, got {v:?}"
            ));
        }
    }
    // Durations of the input segments: the skill's, or the time at full speed.
    let dur: Vec<f64> = (0..n - 1)
        .map(|k| {
            let full = (0..dof)
                .map(|j| (q[k + 1][j] - q[k][j]).abs() / lim.velocity[j])
                .fold(0.0, f64::max);
            if nominal[k] > 0.0 {
                nominal[k].max(1e-6)
            } else {
                full.max(1e-3)
            }
        })
        .collect();
    // Spline segments: the first and last input segments are split in half.
    let split = |dur: &[f64]| -> Vec<f64> {
        let mut h = Vec::with_capacity(dur.len() + 2);
        let last = dur.len() - 1;
        for (k, d) in dur.iter().enumerate() {
            if k == 0 || k == last {
                if k == 0 && k == last {
                    h.extend([d / 3.0, d / 3.0, d / 3.0]);
                } else {
                    h.extend([d / 2.0, d / 2.0]);
                }
            } else {
                h.push(*d);
            }
        }
        h
    };
    // One input segment holds both inserted knots (thirds).
    let mut h = split(&dur);
    let two = n == 2;
    let nominal_h = h.clone();
    // Skill-time speed of every spline segment per joint, for the bound on
    // how fast the path speed may change.
    let (y0, _) = fit(q, &nominal_h);
    let qs: Vec<Vec<f64>> = (0..h.len())
        .map(|i| {
            (0..dof)
                .map(|j| ((y0[j][i + 1] - y0[j][i]) / nominal_h[i]).abs())
                .collect()
        })
        .collect();
    // Path speed r per segment (skill seconds per second, ≤ 1), the ceiling
    // each segment asked for, and the spline at the current durations.
    let mut ceiling = vec![1.0_f64; h.len()];
    let (mut y, mut mm) = fit(q, &h);
    for _ in 0..opts.rounds {
        let f = excess(&y, &mm, &h, lim);
        if f.iter().all(|x| *x <= 1.0) {
            break;
        }
        for i in 0..h.len() {
            if f[i] > 1.0 {
                let r = nominal_h[i] / h[i];
                ceiling[i] = ceiling[i].min(r / (f[i] * (1.0 + opts.slack)));
            }
        }
        let r = speed_profile(&ceiling, &nominal_h, &qs, lim, opts);
        for i in 0..h.len() {
            h[i] = nominal_h[i] / r[i];
        }
        (y, mm) = fit(q, &h);
    }
    let worst = excess(&y, &mm, &h, lim).into_iter().fold(0.0, f64::max);
    if worst > 1.0 {
        let c = worst * (1.0 + 1e-9);
        h.iter_mut().for_each(|x| *x *= c);
        (y, mm) = fit(q, &h);
    }
    // Assemble the knots.
    let knots = h.len() + 1;
    let mut times = vec![0.0; knots];
    for i in 0..h.len() {
        times[i + 1] = times[i] + h[i];
    }
    let mut positions = vec![vec![0.0; dof]; knots];
    let mut velocities = vec![vec![0.0; dof]; knots];
    let mut accelerations = vec![vec![0.0; dof]; knots];
    for j in 0..dof {
        for i in 0..knots {
            positions[i][j] = y[j][i];
            accelerations[i][j] = mm[j][i];
            velocities[i][j] = if i < h.len() {
                end_velocities(y[j][i], y[j][i + 1], mm[j][i], mm[j][i + 1], h[i]).0
            } else {
                0.0
            };
        }
        velocities[0][j] = 0.0;
    }
    let source = if two {
        vec![Some(0), None, None, Some(1)]
    } else {
        let mut s = vec![Some(0), None];
        s.extend((1..n - 1).map(Some));
        s.extend([None, Some(n - 1)]);
        s
    };
    Ok(Timed {
        times,
        positions,
        velocities,
        accelerations,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(dof: usize) -> Limits {
        Limits {
            velocity: vec![0.5; dof],
            acceleration: vec![1.0; dof],
            jerk: vec![10.0; dof],
        }
    }

    /// Cubic Hermite position at `s` in a segment (the same interpolation a
    /// trajectory follower uses with positions and velocities).
    fn hermite(p0: f64, p1: f64, v0: f64, v1: f64, h: f64, s: f64) -> f64 {
        let d = p1 - p0;
        let a2 = (3.0 * d / h - 2.0 * v0 - v1) / h;
        let a3 = (-2.0 * d / h + v0 + v1) / (h * h);
        p0 + v0 * s + a2 * s * s + a3 * s * s * s
    }

    fn sample(t: &Timed, j: usize, at: f64) -> f64 {
        let k = t
            .times
            .partition_point(|x| *x <= at)
            .clamp(1, t.times.len() - 1)
            - 1;
        let h = t.times[k + 1] - t.times[k];
        let s = (at - t.times[k]).clamp(0.0, h);
        hermite(
            t.positions[k][j],
            t.positions[k + 1][j],
            t.velocities[k][j],
            t.velocities[k + 1][j],
            h,
            s,
        )
    }

    /// Independent check: finite differences of the sampled trajectory.
    fn fd_peaks(t: &Timed, j: usize) -> (f64, f64, f64) {
        let dt = 1e-3;
        let end = *t.times.last().unwrap();
        let steps = (end / dt).ceil() as usize + 4;
        let p: Vec<f64> = (0..steps)
            .map(|i| sample(t, j, i as f64 * dt - 2.0 * dt))
            .collect();
        let (mut v, mut a, mut jk) = (0.0_f64, 0.0_f64, 0.0_f64);
        for i in 3..p.len() {
            v = v.max(((p[i] - p[i - 1]) / dt).abs());
            a = a.max(((p[i] - 2.0 * p[i - 1] + p[i - 2]) / (dt * dt)).abs());
            jk = jk
                .max(((p[i] - 3.0 * p[i - 1] + 3.0 * p[i - 2] - p[i - 3]) / (dt * dt * dt)).abs());
        }
        (v, a, jk)
    }

    fn check_limits(t: &Timed, lim: &Limits) {
        for j in 0..lim.velocity.len() {
            let (v, a, jk) = fd_peaks(t, j);
            assert!(v <= lim.velocity[j] * 1.01, "joint {j}: velocity {v}");
            assert!(
                a <= lim.acceleration[j] * 1.02,
                "joint {j}: acceleration {a}"
            );
            assert!(jk <= lim.jerk[j] * 1.05, "joint {j}: jerk {jk}");
        }
    }

    #[test]
    fn spline_passes_the_points_and_starts_and_ends_at_rest() {
        let q: Vec<Vec<f64>> = (0..30)
            .map(|i| {
                let s = i as f64 / 29.0;
                vec![0.3 * s, 0.2 * (3.0 * s).sin()]
            })
            .collect();
        let nominal = vec![0.1; 29];
        let t = retime(&q, &nominal, &limits(2), &RetimeOptions::default()).unwrap();
        for (k, src) in t.source.iter().enumerate() {
            if let Some(i) = src {
                for (a, b) in t.positions[k].iter().zip(&q[*i]) {
                    assert!((a - b).abs() < 1e-12);
                }
            }
        }
        let last = t.times.len() - 1;
        for j in 0..2 {
            assert_eq!(t.velocities[0][j], 0.0);
            assert!(t.velocities[last][j].abs() < 1e-12);
            assert!(t.accelerations[0][j].abs() < 1e-12);
            assert!(t.accelerations[last][j].abs() < 1e-12);
        }
        check_limits(&t, &limits(2));
    }

    #[test]
    fn a_feasible_skill_keeps_its_timing_away_from_the_ends() {
        // Slow sine: well inside the limits except near the ends, where the
        // skill's non-zero start speed needs a ramp from rest.
        let n = 200;
        let q: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                vec![0.1 * (1.0 - (std::f64::consts::PI * s).cos())]
            })
            .collect();
        let nominal = vec![4.0 / (n - 1) as f64; n - 1];
        let t = retime(&q, &nominal, &limits(1), &RetimeOptions::default()).unwrap();
        let end = *t.times.last().unwrap();
        assert!(end < 4.0 * 1.05, "{end}");
        check_limits(&t, &limits(1));
    }

    #[test]
    fn a_sharp_corner_slows_down_only_locally() {
        // Two straight legs at 0.2 rad/s with a right-angle corner between
        // them (the kind of kink an unsmoothed detour has).
        let n = 201;
        let q: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                if s < 0.5 {
                    vec![0.4 * s, 0.0]
                } else {
                    vec![0.2, 0.4 * (s - 0.5)]
                }
            })
            .collect();
        let nominal = vec![2.0 / (n - 1) as f64; n - 1];
        let lim = limits(2);
        let t = retime(&q, &nominal, &lim, &RetimeOptions::default()).unwrap();
        let end = *t.times.last().unwrap();
        check_limits(&t, &lim);
        // A global stretch would take over ten times as long (the corner's
        // jerk excess is ~14); locally the corner costs about a second.
        assert!(end < 3.6, "corner made the motion take {end} s");
        // Far from the corner and the ends the skill's pace is kept.
        let k = t.source.iter().position(|s| *s == Some(50)).unwrap();
        let k1 = t.source.iter().position(|s| *s == Some(51)).unwrap();
        let h = t.times[k1] - t.times[k];
        assert!((h - 0.01).abs() < 1e-3, "segment 50 lasts {h}");
    }

    #[test]
    fn without_skill_timing_runs_as_fast_as_the_limits_allow() {
        let q = vec![vec![0.0, 0.0], vec![0.5, -0.2]];
        let lim = limits(2);
        let t = retime(&q, &[0.0], &lim, &RetimeOptions::default()).unwrap();
        check_limits(&t, &lim);
        let end = *t.times.last().unwrap();
        // Rest to rest over 0.5 rad: at least the bang-bang time 2√(d/a).
        assert!(end >= 2.0 * (0.5_f64 / 1.0).sqrt() * 0.99, "{end}");
        assert!(end < 6.0, "{end}");
        let last = t.positions.last().unwrap();
        assert!((last[0] - 0.5).abs() < 1e-12 && (last[1] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_named() {
        let q = vec![vec![0.0], vec![1.0]];
        let mut lim = limits(1);
        assert!(retime(&q[..1], &[], &lim, &RetimeOptions::default()).is_err());
        assert!(retime(&q, &[1.0, 1.0], &lim, &RetimeOptions::default()).is_err());
        lim.jerk = vec![0.0];
        let e = retime(&q, &[1.0], &lim, &RetimeOptions::default()).unwrap_err();
        assert!(e.contains("jerk"), "{e}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn random_paths_never_exceed_a_limit(
            pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 3..40),
            dt in 0.005f64..0.3,
        ) {
            let q: Vec<Vec<f64>> = pts.iter().map(|(a, b)| vec![*a, *b]).collect();
            let nominal = vec![dt; q.len() - 1];
            let lim = limits(2);
            let t = retime(&q, &nominal, &lim, &RetimeOptions::default()).unwrap();
            check_limits(&t, &lim);
            for w in t.times.windows(2) {
                proptest::prop_assert!(w[1] > w[0]);
            }
        }
    }
}
