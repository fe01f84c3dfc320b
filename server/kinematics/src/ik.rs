//! Inverse kinematics: weighted, clamping-aware damped least squares with
//! joint-limit avoidance and a null-space pull toward a rest posture.
//!
//! One iteration, for the stacked task error `e` (position, then weighted
//! orientation) and Jacobian `J`:
//!
//! * joint weights `W = diag(1 + |∂H/∂qᵢ|)` while joint `i` moves toward a
//!   limit (Chan & Dubey's limit-avoidance criterion
//!   `H(q) = Σ (uᵢ−lᵢ)² / (4 (uᵢ−qᵢ)(qᵢ−lᵢ))`), 1 otherwise;
//! * weighted DLS step `Δq = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹ e`;
//! * null-space term `(I − J⁺J) k (q_rest − q)`;
//! * clamping awareness: a joint whose step would leave its limits is
//!   stepped exactly to the limit (minus a margin) and removed from the
//!   active set, and the remaining joints re-solve for the rest of the error.
//!
//! So limits are part of every step, never a clamp applied afterwards.

use nalgebra::{DMatrix, DVector, Isometry3, UnitQuaternion, Vector3};

use crate::{Chain, KinematicsError};

/// What orientation the tool should have.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OrientationTarget {
    /// Position only (3 constraints).
    Free,
    /// A full orientation of the tip frame in the base frame (6 constraints).
    Full(UnitQuaternion<f64>),
    /// A tip-frame axis must point along a base-frame direction; rotation about
    /// it is free (5 constraints).
    Axis {
        /// Axis in the tip frame (e.g. z of `right_hand`).
        tool_axis: Vector3<f64>,
        /// Direction in the base frame (e.g. −z: pointing down).
        direction: Vector3<f64>,
    },
}

/// A pose target for the tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkTarget {
    /// Tip origin in the base frame, metres.
    pub position: Vector3<f64>,
    /// Orientation constraint.
    pub orientation: OrientationTarget,
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct IkOptions {
    /// Iteration cap per solve.
    pub max_iterations: usize,
    /// Position tolerance, metres.
    pub position_tolerance: f64,
    /// Orientation tolerance, radians.
    pub orientation_tolerance: f64,
    /// Damping λ of the least squares.
    pub damping: f64,
    /// Metres per radian: weight of orientation errors against position errors.
    pub orientation_weight: f64,
    /// Rest posture for the null-space pull (None: no pull).
    pub rest: Option<Vec<f64>>,
    /// Gain `k` of the null-space pull per iteration.
    pub rest_gain: f64,
    /// Largest change of any joint per iteration, radians.
    pub max_step: f64,
    /// Distance kept from every joint limit, radians (or metres).
    pub limit_margin: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            position_tolerance: 1e-5,
            orientation_tolerance: 1e-4,
            damping: 0.01,
            orientation_weight: 0.3,
            rest: None,
            rest_gain: 0.05,
            max_step: 0.2,
            limit_margin: 1e-3,
        }
    }
}

/// A converged solution.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint values, chain order.
    pub q: Vec<f64>,
    /// Remaining position error, metres.
    pub position_error: f64,
    /// Remaining orientation error, radians.
    pub orientation_error: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Task error and Jacobian rows for a target.
pub(crate) fn task_error(
    tip: &Isometry3<f64>,
    jac: &nalgebra::Matrix6xX<f64>,
    target: &IkTarget,
    wo: f64,
) -> (DVector<f64>, DMatrix<f64>, f64, f64) {
    let n = jac.ncols();
    let ep = target.position - tip.translation.vector;
    let jp = jac.fixed_rows::<3>(0);
    let jw = jac.fixed_rows::<3>(3);
    match target.orientation {
        OrientationTarget::Free => {
            let e = DVector::from_column_slice(ep.as_slice());
            let j = DMatrix::from_fn(3, n, |r, c| jp[(r, c)]);
            (e, j, ep.norm(), 0.0)
        }
        OrientationTarget::Full(qt) => {
            let ew = (qt * tip.rotation.inverse()).scaled_axis();
            let mut e = DVector::zeros(6);
            e.fixed_rows_mut::<3>(0).copy_from(&ep);
            e.fixed_rows_mut::<3>(3).copy_from(&(ew * wo));
            let j = DMatrix::from_fn(6, n, |r, c| {
                if r < 3 {
                    jp[(r, c)]
                } else {
                    wo * jw[(r - 3, c)]
                }
            });
            (e, j, ep.norm(), ew.norm())
        }
        OrientationTarget::Axis {
            tool_axis,
            direction,
        } => {
            let a = tip.rotation * tool_axis.normalize();
            let d = direction.normalize();
            let cross = a.cross(&d);
            let angle = cross.norm().atan2(a.dot(&d));
            // Rotation vector taking a onto d (axis ⟂ a), in the plane ⟂ a.
            let ew = if cross.norm() > 1e-12 {
                cross.normalize() * angle
            } else if a.dot(&d) < 0.0 {
                // Opposite: any perpendicular axis.
                let p = if a.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                };
                a.cross(&p).normalize() * std::f64::consts::PI
            } else {
                Vector3::zeros()
            };
            let p1 = if a.x.abs() < 0.9 {
                a.cross(&Vector3::x())
            } else {
                a.cross(&Vector3::y())
            }
            .normalize();
            let p2 = a.cross(&p1);
            let mut e = DVector::zeros(5);
            e.fixed_rows_mut::<3>(0).copy_from(&ep);
            e[3] = wo * p1.dot(&ew);
            e[4] = wo * p2.dot(&ew);
            let j = DMatrix::from_fn(5, n, |r, c| match r {
                0..=2 => jp[(r, c)],
                3 => wo * (p1.x * jw[(0, c)] + p1.y * jw[(1, c)] + p1.z * jw[(2, c)]),
                _ => wo * (p2.x * jw[(0, c)] + p2.y * jw[(1, c)] + p2.z * jw[(2, c)]),
            });
            (e, j, ep.norm(), angle)
        }
    }
}

/// Gradient of Chan & Dubey's limit criterion for one joint (0 if unbounded).
pub(crate) fn limit_gradient(q: f64, l: f64, u: f64) -> f64 {
    if !l.is_finite() || !u.is_finite() {
        return 0.0;
    }
    let du = (u - q).max(1e-9);
    let dl = (q - l).max(1e-9);
    (u - l).powi(2) * (2.0 * q - u - l) / (4.0 * du * du * dl * dl)
}

/// Caps the Cartesian error fed to the linearisation at 0.1 (metres, or
/// weighted radians), which keeps each step local.
pub(crate) fn cap_error(e: &mut DVector<f64>) {
    let en = e.norm();
    if en > 0.1 {
        *e *= 0.1 / en;
    }
}

/// The inverse joint weights `W⁻¹` of one iteration (module docs): joint
/// `i` gets `1 / (1 + |∂H/∂qᵢ|)` while it moves toward a limit (its
/// criterion gradient grew since the previous iteration, kept in
/// `prev_grad`), 1 otherwise.
pub(crate) fn limit_weights(
    q: &[f64],
    limits: &[crate::JointLimits],
    prev_grad: &mut [f64],
) -> Vec<f64> {
    let mut winv = vec![1.0_f64; q.len()];
    for i in 0..q.len() {
        let g = limit_gradient(q[i], limits[i].lower, limits[i].upper);
        if g.abs() > prev_grad[i].abs() {
            winv[i] = 1.0 / (1.0 + g.abs());
        }
        prev_grad[i] = g;
    }
    winv
}

/// Cholesky factor of the damped normal matrix `J W⁻¹ Jᵀ + λ² I`, with
/// `jw = J W⁻¹` (None when it is not positive definite).
pub(crate) fn damped_normal(
    jw: &DMatrix<f64>,
    j: &DMatrix<f64>,
    damping: f64,
) -> Option<nalgebra::Cholesky<f64, nalgebra::Dyn>> {
    let mut a = jw * j.transpose();
    for r in 0..a.nrows() {
        a[(r, r)] += damping * damping;
    }
    a.cholesky()
}

impl Chain {
    /// Solves IK for one target from `seed` (Eq. of the module docs).
    /// `seed` outside the limits is first moved inside.
    pub fn ik(
        &self,
        target: &IkTarget,
        seed: &[f64],
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        self.ik_indexed(target, seed, opts, 0)
    }

    fn ik_indexed(
        &self,
        target: &IkTarget,
        seed: &[f64],
        opts: &IkOptions,
        waypoint: usize,
    ) -> Result<IkSolution, KinematicsError> {
        if seed.len() != self.dof() {
            return Err(KinematicsError::WrongLength {
                expected: self.dof(),
                got: seed.len(),
            });
        }
        if !target.position.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite("IK target position"));
        }
        let n = self.dof();
        let limits = self.limits();
        let lo: Vec<f64> = limits.iter().map(|l| l.lower + opts.limit_margin).collect();
        let hi: Vec<f64> = limits.iter().map(|l| l.upper - opts.limit_margin).collect();
        let mut q: Vec<f64> = seed
            .iter()
            .enumerate()
            .map(|(i, v)| v.clamp(lo[i], hi[i]))
            .collect();
        let wo = opts.orientation_weight;
        let mut prev_grad = vec![0.0_f64; n];
        let (mut pe, mut oe) = (f64::INFINITY, f64::INFINITY);
        for it in 0..=opts.max_iterations {
            let (tip, jac) = self.jacobian(&q)?;
            let (mut e, j, pe_now, oe_now) = task_error(&tip, &jac, target, wo);
            pe = pe_now;
            oe = oe_now;
            if pe <= opts.position_tolerance && oe <= opts.orientation_tolerance {
                return Ok(IkSolution {
                    q,
                    position_error: pe,
                    orientation_error: oe,
                    iterations: it,
                });
            }
            if it == opts.max_iterations {
                break;
            }
            cap_error(&mut e);
            let winv = limit_weights(&q, &limits, &mut prev_grad);
            let mut active = vec![true; n];
            let mut dq = DVector::<f64>::zeros(n);
            for _pass in 0..=n {
                // Residual error after the saturated joints' fixed steps.
                let mut e_rem = e.clone();
                for i in 0..n {
                    if !active[i] {
                        e_rem -= j.column(i) * dq[i];
                    }
                }
                let mut jw = j.clone();
                for i in 0..n {
                    let s = if active[i] { winv[i] } else { 0.0 };
                    jw.column_mut(i).scale_mut(s);
                }
                // A = J W⁻¹ Jᵀ + λ² I (W⁻¹ folded into jw = J W⁻¹, masked).
                let Some(chol) = damped_normal(&jw, &j, opts.damping) else {
                    break;
                };
                let y = chol.solve(&e_rem);
                let step = jw.transpose() * y;
                // Null-space pull toward the rest posture, projected through
                // N = I − J⁺J with the same weighted, masked pseudo-inverse.
                let mut step = step;
                // Only while far from converged: the damped projection leaks a
                // little into the task, which would stall the final digits.
                let far =
                    pe > 10.0 * opts.position_tolerance || oe > 10.0 * opts.orientation_tolerance;
                if let (Some(rest), true) = (&opts.rest, far) {
                    let z = DVector::from_fn(n, |i, _| {
                        if active[i] {
                            opts.rest_gain * (rest[i] - q[i]) * winv[i]
                        } else {
                            0.0
                        }
                    });
                    let jz = &j * &z;
                    let corr = jw.transpose() * chol.solve(&jz);
                    step += z - corr;
                }
                let mut violated = false;
                for i in 0..n {
                    if active[i] {
                        dq[i] = step[i];
                        let nq = q[i] + dq[i];
                        if nq < lo[i] || nq > hi[i] {
                            active[i] = false;
                            dq[i] = nq.clamp(lo[i], hi[i]) - q[i];
                            violated = true;
                        }
                    }
                }
                if !violated {
                    break;
                }
            }
            let m = dq.amax();
            if m > opts.max_step {
                dq *= opts.max_step / m;
            }
            for i in 0..n {
                q[i] = (q[i] + dq[i]).clamp(lo[i], hi[i]);
            }
        }
        Err(KinematicsError::IkFailed {
            waypoint,
            target: [target.position.x, target.position.y, target.position.z],
            position_error: pe,
            orientation_error: oe,
            iterations: opts.max_iterations,
        })
    }

    /// Polishes a solution to machine precision: undamped Gauss–Newton steps
    /// on the task error (no null-space terms, so the posture does not
    /// drift), inside the joint limits. For callers that differentiate the
    /// joint path (timing), where solver tolerance would show as noise.
    /// Returns the remaining (position, orientation) error.
    pub fn refine(
        &self,
        target: &IkTarget,
        q: &mut [f64],
        steps: usize,
    ) -> Result<(f64, f64), KinematicsError> {
        let limits = self.limits();
        let mut err = (f64::INFINITY, f64::INFINITY);
        for _ in 0..=steps {
            let (tip, jac) = self.jacobian(q)?;
            let (e, j, pe, oe) = task_error(&tip, &jac, target, 1.0);
            err = (pe, oe);
            if pe < 1e-11 && oe < 1e-11 {
                break;
            }
            let mut a = &j * j.transpose();
            for r in 0..a.nrows() {
                a[(r, r)] += 1e-12;
            }
            let Some(ch) = a.cholesky() else { break };
            let dq = j.transpose() * ch.solve(&e);
            for (i, v) in q.iter_mut().enumerate() {
                *v = (*v + dq[i]).clamp(limits[i].lower, limits[i].upper);
            }
        }
        Ok(err)
    }

    /// Solves IK along a path, each waypoint seeded from the previous solution
    /// so the joint path is continuous. The first waypoint starts from `seed`
    /// and, if that fails, from the rest posture turned toward the target.
    /// Errors name the first waypoint that cannot be reached.
    pub fn ik_path(
        &self,
        targets: &[IkTarget],
        seed: &[f64],
        opts: &IkOptions,
    ) -> Result<Vec<IkSolution>, KinematicsError> {
        let mut out: Vec<IkSolution> = Vec::with_capacity(targets.len());
        for (k, t) in targets.iter().enumerate() {
            let sol = match out.last() {
                Some(prev) => self.ik_indexed(t, &prev.q.clone(), opts, k)?,
                None => match self.ik_indexed(t, seed, opts, k) {
                    Ok(s) => s,
                    Err(first_err) => {
                        let mut alt = opts.rest.clone().unwrap_or_else(|| seed.to_vec());
                        if let Some(a0) = alt.first_mut() {
                            *a0 = t.position.y.atan2(t.position.x);
                        }
                        self.ik_indexed(t, &alt, opts, k).map_err(|_| first_err)?
                    }
                },
            };
            out.push(sol);
        }
        Ok(out)
    }
}
