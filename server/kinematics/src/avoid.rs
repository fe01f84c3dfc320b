//! Whole-arm obstacle avoidance in the null space of the tool task.
//!
//! [`ArmGeometry`] holds the links' collision primitives, fixed in the frames
//! of their chain anchors, so that one pass of forward kinematics places them
//! all. [`ArmGeometry::clearances`] measures every link against every
//! obstacle (signed: negative = penetration depth).
//!
//! [`Chain::ik_path_avoiding`] solves IK along a tool path with a repulsive
//! term in the null space of the tool task. Per iteration, with the task
//! error `e`, the task Jacobian `J`, joint weights `W` (Chan & Dubey's
//! joint-limit criterion, as in [`crate::ik`]) and `J# = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹`:
//!
//! ```text
//! Δq = J# e + (I − J# J) z,
//! z  = Σ_links w(dᵢ) (−J_pᵢᵀ nᵢ) + k (q_rest − q),
//! w(d) = g ((d₀ − d) / d₀)²   for d < d₀ (the influence distance), else 0,
//! ```
//!
//! where `dᵢ` is the signed distance from link primitive `i` to an obstacle
//! (parry's contact query), `nᵢ` the unit normal at the link's closest point
//! pointing toward the obstacle and `J_pᵢ` the translational Jacobian of that
//! point: `−J_pᵢᵀ nᵢ` is the joint direction that increases `dᵢ` fastest.
//! Projected through `I − J# J` it moves the links without moving the tool
//! (to first order; each waypoint ends with undamped task-only steps so the
//! tool pose is exact). Joint limits are kept by the weights and by clamping
//! every step inside the limits.

use nalgebra::{DMatrix, DVector, Isometry3, Point3, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::collision::primitive_shape;
use crate::ik::{cap_error, damped_normal, limit_gradient, limit_weights, task_error};
use crate::{Chain, IkOptions, IkSolution, IkTarget, JointKind, KinematicsError};

/// An obstacle for the arm: a convex shape placed in the base frame.
#[derive(Debug, Clone)]
pub struct ArmObstacle {
    /// Identifier reported in clearances.
    pub id: String,
    /// Pose of the shape in the base frame.
    pub pose: Isometry3<f64>,
    /// The shape (parry conventions).
    pub shape: SharedShape,
}

#[derive(Debug, Clone)]
struct LinkPrimitive {
    /// Index into [`ArmGeometry::links`].
    link: usize,
    /// Index into the chain's path after which the anchor is placed (None = base).
    anchor: Option<usize>,
    /// Pose of the shape in the anchor frame.
    local: Isometry3<f64>,
    shape: SharedShape,
    /// Bounding sphere in the shape's frame.
    center: Point3<f64>,
    radius: f64,
}

/// The collision primitives of a chain's links, ready to be placed by one
/// pass of forward kinematics.
#[derive(Debug, Clone)]
pub struct ArmGeometry {
    links: Vec<String>,
    prims: Vec<LinkPrimitive>,
}

impl ArmGeometry {
    /// The geometry of every link attached to `chain` that has collision
    /// primitives, except the links named in `exclude`.
    pub fn new(chain: &Chain, exclude: &[&str]) -> Self {
        let model = chain.model();
        let mut links: Vec<String> = Vec::new();
        let mut prims = Vec::new();
        for (li, anchor, acc) in &chain.attached {
            let link = &model.links[*li];
            if link.collisions.is_empty() || exclude.contains(&link.name.as_str()) {
                continue;
            }
            let idx = links.len();
            links.push(link.name.clone());
            for (origin, prim) in &link.collisions {
                let (local, shape) = primitive_shape(origin, prim);
                let bs = shape.compute_local_bounding_sphere();
                prims.push(LinkPrimitive {
                    link: idx,
                    anchor: *anchor,
                    local: acc * local,
                    shape,
                    center: bs.center,
                    radius: bs.radius,
                });
            }
        }
        Self { links, prims }
    }

    /// Names of the links with geometry, in chain order.
    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// Signed distance of every link to every obstacle at joint values `q`:
    /// `out[link][obstacle]`, the minimum over the link's primitives
    /// (negative = penetration depth).
    pub fn clearances(
        &self,
        chain: &Chain,
        q: &[f64],
        obstacles: &[ArmObstacle],
    ) -> Result<Vec<Vec<f64>>, KinematicsError> {
        let mut out = vec![vec![f64::INFINITY; obstacles.len()]; self.links.len()];
        self.fold_clearances(chain, q, obstacles, &mut out)?;
        Ok(out)
    }

    /// Lowers `table[link][obstacle]` to the signed distance of that link to
    /// that obstacle at joint values `q` where it is smaller: the minimum over
    /// many configurations, folded one configuration at a time. A pair whose
    /// bounding spheres are already at least the slot's value apart is
    /// skipped: the sphere distance |c₁ − c₂| − r₁ − r₂ is a lower bound of
    /// the signed distance (also of a penetration, which separating the
    /// spheres would end), so the minimum is exact.
    pub fn fold_clearances(
        &self,
        chain: &Chain,
        q: &[f64],
        obstacles: &[ArmObstacle],
        table: &mut [Vec<f64>],
    ) -> Result<(), KinematicsError> {
        chain.check(q)?;
        if table.len() != self.links.len() || table.iter().any(|r| r.len() != obstacles.len()) {
            return Err(KinematicsError::Collision(format!(
                "a clearance table of {} links × {} obstacles is needed",
                self.links.len(),
                obstacles.len()
            )));
        }
        let frames = chain.path_frames(q);
        let bounds: Vec<_> = obstacles
            .iter()
            .map(|o| o.shape.compute_bounding_sphere(&o.pose))
            .collect();
        for p in &self.prims {
            let pose = anchor_pose(&frames, p.anchor) * p.local;
            let c = pose * p.center;
            for (oi, (o, b)) in obstacles.iter().zip(&bounds).enumerate() {
                let slot = &mut table[p.link][oi];
                if (c - b.center).norm() - p.radius - b.radius >= *slot {
                    continue;
                }
                let d = crate::signed_distance(&pose, &p.shape, &o.pose, &o.shape)?;
                *slot = slot.min(d);
            }
        }
        Ok(())
    }
}

fn anchor_pose(frames: &[Isometry3<f64>], anchor: Option<usize>) -> Isometry3<f64> {
    anchor
        .map(|a| frames[a])
        .unwrap_or_else(Isometry3::identity)
}

/// Settings of [`Chain::ik_path_avoiding`].
#[derive(Debug, Clone, PartialEq)]
pub struct AvoidOptions {
    /// Distance below which a link is pushed away from an obstacle, metres.
    pub influence: f64,
    /// Gain `g` of the repulsion (metres of link motion per iteration at
    /// contact, per metre of lever arm).
    pub gain: f64,
    /// Iterations per waypoint.
    pub iterations: usize,
    /// Iterations at the first waypoint (it may start inside an obstacle).
    pub first_iterations: usize,
    /// Undamped task-only steps closing each waypoint.
    pub polish_steps: usize,
    /// Distance below which the repulsion is multiplied by
    /// `critical_boost`, metres (the caller sets it to the margin plus a little).
    pub critical: f64,
    /// Factor of the repulsion below `critical`.
    pub critical_boost: f64,
    /// Weight of the pull toward the rest posture, relative to `IkOptions::rest_gain`.
    pub rest_weight: f64,
    /// Fraction of each joint's velocity limit the avoidance may use
    /// between waypoints (with time stamps).
    pub velocity_fraction: f64,
}

impl Default for AvoidOptions {
    fn default() -> Self {
        Self {
            influence: 0.08,
            gain: 0.4,
            iterations: 12,
            first_iterations: 300,
            polish_steps: 3,
            velocity_fraction: 0.8,
            critical: 0.0,
            critical_boost: 4.0,
            rest_weight: 0.2,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Bound {
    center: Point3<f64>,
    radius: f64,
}

impl Chain {
    /// Translational Jacobian (3 × dof) of a point `p` (base frame) rigidly
    /// attached after path position `anchor`.
    fn point_jacobian(
        &self,
        frames: &[Isometry3<f64>],
        anchor: Option<usize>,
        p: &Vector3<f64>,
    ) -> DMatrix<f64> {
        let mut jp = DMatrix::zeros(3, self.dof());
        let Some(a) = anchor else { return jp };
        for (c, &i) in self.actuated.iter().enumerate() {
            if i > a {
                break;
            }
            let joint = &self.model().joints[self.path[i]];
            let f = frames[i];
            let z = f.rotation * joint.axis;
            let col = match joint.kind {
                JointKind::Prismatic => z,
                _ => z.cross(&(p - f.translation.vector)),
            };
            jp.fixed_view_mut::<3, 1>(0, c).copy_from(&col);
        }
        jp
    }

    /// Repulsion gradient `z` (joint space) at `frames`; returns whether any
    /// link is within the influence distance.
    fn repulsion(
        &self,
        frames: &[Isometry3<f64>],
        geom: &ArmGeometry,
        obstacles: &[ArmObstacle],
        bounds: &[Bound],
        avoid: &AvoidOptions,
        z: &mut DVector<f64>,
    ) -> bool {
        let mut active = false;
        for p in &geom.prims {
            let pose = anchor_pose(frames, p.anchor) * p.local;
            let c = pose * p.center;
            for (o, b) in obstacles.iter().zip(bounds) {
                if (c - b.center).norm() - p.radius - b.radius > avoid.influence {
                    continue;
                }
                let Ok(Some(ct)) = parry3d_f64::query::contact(
                    &pose,
                    p.shape.as_ref(),
                    &o.pose,
                    o.shape.as_ref(),
                    avoid.influence,
                ) else {
                    continue;
                };
                if ct.dist >= avoid.influence {
                    continue;
                }
                active = true;
                let s = (avoid.influence - ct.dist) / avoid.influence;
                let mut w = avoid.gain * s * s;
                if ct.dist < avoid.critical {
                    w *= avoid.critical_boost;
                }
                let jp = self.point_jacobian(frames, p.anchor, &ct.point1.coords);
                let n = ct.normal1.into_inner();
                // −J_pᵀ n: the joint direction increasing the distance.
                *z -= jp.transpose() * DVector::from_column_slice(n.as_slice()) * w;
            }
        }
        active
    }

    /// One waypoint: up to `iterations` repulsive DLS steps from `q`, then
    /// task-only polishing. Returns the remaining (position, orientation) error.
    #[allow(clippy::too_many_arguments)]
    fn solve_avoiding(
        &self,
        target: &IkTarget,
        q: &mut [f64],
        opts: &IkOptions,
        geom: &ArmGeometry,
        obstacles: &[ArmObstacle],
        bounds: &[Bound],
        avoid: &AvoidOptions,
        iterations: usize,
        max_change: Option<&[f64]>,
    ) -> Result<(f64, f64), KinematicsError> {
        let n = self.dof();
        let limits = self.limits();
        let mut lo: Vec<f64> = limits.iter().map(|l| l.lower + opts.limit_margin).collect();
        let mut hi: Vec<f64> = limits.iter().map(|l| l.upper - opts.limit_margin).collect();
        // Velocity limits: no joint moves more than `max_change` from where
        // this waypoint started.
        if let Some(m) = max_change {
            for i in 0..n {
                lo[i] = lo[i].max(q[i] - m[i]);
                hi[i] = hi[i].min(q[i] + m[i]);
            }
        }
        let wo = opts.orientation_weight;
        let mut prev_grad: Vec<f64> = (0..n)
            .map(|i| limit_gradient(q[i], limits[i].lower, limits[i].upper))
            .collect();
        for _ in 0..iterations {
            let frames = self.path_frames(q);
            let (tip, jac) = self.jacobian_from_frames(&frames);
            let (mut e, j, pe, oe) = task_error(&tip, &jac, target, wo);
            let mut z = DVector::<f64>::zeros(n);
            let active = self.repulsion(&frames, geom, obstacles, bounds, avoid, &mut z);
            let converged = pe <= opts.position_tolerance && oe <= opts.orientation_tolerance;
            if converged && !active {
                break;
            }
            if let Some(rest) = &opts.rest {
                for i in 0..n {
                    z[i] += opts.rest_gain * avoid.rest_weight * (rest[i] - q[i]);
                }
            }
            cap_error(&mut e);
            let winv = limit_weights(q, &limits, &mut prev_grad);
            let mut jw = j.clone();
            for (i, w) in winv.iter().enumerate() {
                jw.column_mut(i).scale_mut(*w);
            }
            let Some(chol) = damped_normal(&jw, &j, opts.damping) else {
                break;
            };
            for i in 0..n {
                z[i] *= winv[i];
            }
            let jz = &j * &z;
            let dq_null = &z - jw.transpose() * chol.solve(&jz);
            let mut dq = jw.transpose() * chol.solve(&e) + dq_null;
            let m = dq.amax();
            if m > opts.max_step {
                dq *= opts.max_step / m;
            }
            if converged && m < 1e-5 {
                break;
            }
            for i in 0..n {
                q[i] = (q[i] + dq[i]).clamp(lo[i], hi[i]);
            }
        }
        let (pe, oe) = self.refine(target, q, avoid.polish_steps)?;
        for i in 0..n {
            q[i] = q[i].clamp(limits[i].lower, limits[i].upper);
        }
        Ok((pe, oe))
    }

    /// Solves IK along `targets` keeping the links of `geom` away from
    /// `obstacles` with the null space of the tool task (module docs). The
    /// first waypoint is solved as by [`Chain::ik_path`] and then given
    /// [`AvoidOptions::first_iterations`]; each later one starts from the
    /// previous solution. With `times` (seconds, one per target) no joint
    /// moves faster than [`AvoidOptions::velocity_fraction`] of its velocity
    /// limit between waypoints while avoiding. Errors name the first waypoint
    /// the tool cannot reach (position or orientation beyond ten times the
    /// tolerances).
    #[allow(clippy::too_many_arguments)]
    pub fn ik_path_avoiding(
        &self,
        geom: &ArmGeometry,
        targets: &[IkTarget],
        times: Option<&[f64]>,
        seed: &[f64],
        opts: &IkOptions,
        obstacles: &[ArmObstacle],
        avoid: &AvoidOptions,
    ) -> Result<Vec<IkSolution>, KinematicsError> {
        let Some(first) = targets.first() else {
            return Ok(vec![]);
        };
        let bounds: Vec<Bound> = obstacles
            .iter()
            .map(|o| {
                let b = o.shape.compute_bounding_sphere(&o.pose);
                Bound {
                    center: b.center,
                    radius: b.radius,
                }
            })
            .collect();
        let start = self.ik_path(std::slice::from_ref(first), seed, opts)?;
        let mut q = start[0].q.clone();
        let mut out = Vec::with_capacity(targets.len());
        let vmax: Vec<f64> = self.limits().iter().map(|l| l.velocity).collect();
        let mut cap = vec![0.0; self.dof()];
        for (k, t) in targets.iter().enumerate() {
            let iters = if k == 0 {
                avoid.first_iterations
            } else {
                avoid.iterations
            };
            let max_change = match times {
                Some(ts) if k > 0 && ts.len() == targets.len() => {
                    let dt = (ts[k] - ts[k - 1]).max(0.0);
                    for (c, v) in cap.iter_mut().zip(&vmax) {
                        *c = avoid.velocity_fraction * v * dt;
                    }
                    Some(cap.as_slice())
                }
                _ => None,
            };
            let (pe, oe) = self.solve_avoiding(
                t, &mut q, opts, geom, obstacles, &bounds, avoid, iters, max_change,
            )?;
            if pe > 10.0 * opts.position_tolerance || oe > 10.0 * opts.orientation_tolerance {
                // Fall back to the plain solver from here (no repulsion).
                let sol = self.ik(t, &q, opts).map_err(|e| match e {
                    KinematicsError::IkFailed {
                        target,
                        position_error,
                        orientation_error,
                        iterations,
                        ..
                    } => KinematicsError::IkFailed {
                        waypoint: k,
                        target,
                        position_error,
                        orientation_error,
                        iterations,
                    },
                    other => other,
                })?;
                q = sol.q.clone();
                out.push(sol);
                continue;
            }
            out.push(IkSolution {
                q: q.clone(),
                position_error: pe,
                orientation_error: oe,
                iterations: iters,
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::{ArmGeometry, ArmObstacle, anchor_pose};
    use crate::sawyer;
    use nalgebra::Isometry3;
    use parry3d_f64::shape::SharedShape;
    use proptest::prelude::*;

    fn boxes(centres: &[(f64, f64, f64)]) -> Vec<ArmObstacle> {
        centres
            .iter()
            .enumerate()
            .map(|(i, &(x, y, z))| ArmObstacle {
                id: format!("b{i}"),
                pose: Isometry3::translation(x, y, z),
                shape: SharedShape::cuboid(0.08, 0.05, 0.15),
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(17), ..ProptestConfig::default() })]

        /// The folded minimum with the bounding-sphere skip equals the
        /// minimum of every pair's signed distance computed one by one.
        #[test]
        fn folding_skips_nothing_that_would_lower_a_clearance(
            qs in proptest::collection::vec(proptest::collection::vec(-1.5f64..1.5, 7), 1..6),
            centres in proptest::collection::vec((0.2f64..0.9, -0.5f64..0.5, -0.2f64..0.6), 1..4),
        ) {
            let chain = sawyer::chain(sawyer::TIP_FRAME).unwrap();
            let geom = ArmGeometry::new(&chain, &[]);
            let obstacles = boxes(&centres);
            let qs: Vec<Vec<f64>> = qs
                .into_iter()
                .map(|q| {
                    q.iter()
                        .zip(chain.limits())
                        .map(|(v, l)| v.clamp(l.lower, l.upper))
                        .collect()
                })
                .collect();
            let mut folded = vec![vec![f64::INFINITY; obstacles.len()]; geom.links().len()];
            let mut brute = folded.clone();
            for q in &qs {
                geom.fold_clearances(&chain, q, &obstacles, &mut folded).unwrap();
                let frames = chain.path_frames(q);
                for p in &geom.prims {
                    let pose = anchor_pose(&frames, p.anchor) * p.local;
                    for (oi, o) in obstacles.iter().enumerate() {
                        let d = crate::signed_distance(&pose, &p.shape, &o.pose, &o.shape).unwrap();
                        brute[p.link][oi] = brute[p.link][oi].min(d);
                    }
                }
            }
            prop_assert_eq!(folded, brute);
        }
    }

    #[test]
    fn a_table_of_the_wrong_shape_is_refused() {
        let chain = sawyer::chain(sawyer::TIP_FRAME).unwrap();
        let geom = ArmGeometry::new(&chain, &[]);
        let obstacles = boxes(&[(0.6, 0.0, 0.1)]);
        let mut table = vec![vec![f64::INFINITY; 2]; geom.links().len()];
        let err = geom
            .fold_clearances(&chain, &sawyer::NEUTRAL, &obstacles, &mut table)
            .unwrap_err();
        assert!(err.to_string().contains("1 obstacles"), "{err}");
    }
}
