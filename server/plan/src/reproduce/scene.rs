//! Scene preparation: the request validated and compiled once (obstacles to
//! exact parry geometry with bounding balls, the phase grid, start, goal,
//! the unadjusted reference, the phase responsibilities and the component
//! ellipses), handed to every method and to the verification as [`Prepared`].

use super::reference::{Responsibilities, phase_responsibilities, reference_path};
use super::request::{ReproduceParams, Tuning, validate_params};
use crate::ellipse::{Ellipse, component_ellipses};
use crate::geometry::{Geometry, V3};
use crate::{Obstacle, PlanError};
use lfd_learn::{Component, TrainedModel};

/// A position (2 or 3 coordinates) as a planner vector (z = 0 in 2-D).
pub(crate) fn v3(p: &[f64]) -> V3 {
    V3::from_fn(|i, _| p.get(i).copied().unwrap_or(0.0))
}

/// Compiled obstacle with its request data.
pub(crate) struct SceneObstacle<'a> {
    pub(crate) obstacle: &'a Obstacle,
    pub(crate) geom: Geometry,
    pub(crate) center: V3,
    pub(crate) radius: f64,
}

impl SceneObstacle<'_> {
    /// Cheap lower bound of the distance from segment a-b to the obstacle.
    pub(crate) fn segment_lower_bound(&self, a: &V3, b: &V3) -> f64 {
        crate::geometry::point_segment_distance(&self.center, a, b) - self.radius
    }
    /// Cheap lower bound of the distance from point p to the obstacle.
    pub(crate) fn point_lower_bound(&self, p: &V3) -> f64 {
        (p - self.center).norm() - self.radius
    }
}

/// Compiles the obstacles for dimension `dim` (a degenerate hull is an error).
pub(crate) fn compile<'a>(
    obstacles: &'a [Obstacle],
    dim: usize,
) -> Result<Vec<SceneObstacle<'a>>, PlanError> {
    obstacles
        .iter()
        .map(|o| {
            let geom = Geometry::new(o, dim).ok_or_else(|| PlanError::InvalidObstacle {
                id: o.id.clone(),
                problem: "points: degenerate convex hull".into(),
            })?;
            let (center, radius) = geom.bounding_ball();
            Ok(SceneObstacle {
                obstacle: o,
                geom,
                center,
                radius,
            })
        })
        .collect()
}

/// What every entry point ([`super::reproduce_with`], [`super::adjusted_gmm`])
/// starts from: the planning context (compiled scene, tool, margin, constants),
/// the phase grid, start, goal, the unadjusted reference at those phases, the
/// responsibilities h_i(s_j) and the component ellipses (Eq. 22-23).
pub(crate) struct Prepared<'a> {
    pub(crate) ctx: Ctx<'a>,
    pub(crate) phases: Vec<f64>,
    pub(crate) start: V3,
    pub(crate) goal: V3,
    pub(crate) reference: Vec<V3>,
    /// Row j: the responsibilities of the components at phase j (Eq. 9 on
    /// the time marginal).
    pub(crate) h: Responsibilities,
    /// Component ellipses at the request's confidence.
    pub(crate) ellipses: Vec<Ellipse>,
    /// The model's components.
    pub(crate) components: &'a [Component],
}

/// Validates the request and builds the [`Prepared`] context.
pub(crate) fn prepare<'a>(
    model: &'a TrainedModel,
    params: &'a ReproduceParams,
    tuning: &'a Tuning,
) -> Result<Prepared<'a>, PlanError> {
    validate_params(model, params)?;
    let dim = model.dim;
    let n = params.steps;
    let scene = compile(&params.obstacles, dim)?;
    let phases: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
    let start = v3(params.start.as_deref().unwrap_or(&model.start));
    let goal = v3(params.goal.as_deref().unwrap_or(&model.goal));
    let (reference, _) = reference_path(&model.gmm, &phases, &start, &goal, tuning);
    let h = phase_responsibilities(&model.gmm, &phases);
    let ellipses = component_ellipses(model.gmm.components(), params.confidence);
    Ok(Prepared {
        ctx: Ctx {
            scene,
            r: params.tool_radius,
            margin: params.margin,
            tuning,
            dim,
        },
        phases,
        start,
        goal,
        reference,
        h,
        ellipses,
        components: model.gmm.components(),
    })
}

/// Planning context: the compiled scene, tool radius, margin and constants.
pub(crate) struct Ctx<'a> {
    pub(crate) scene: Vec<SceneObstacle<'a>>,
    pub(crate) r: f64,
    pub(crate) margin: f64,
    pub(crate) tuning: &'a Tuning,
    pub(crate) dim: usize,
}

impl Ctx<'_> {
    /// Clearance the answer plans to: margin + [`Tuning::plan_epsilon`].
    pub(crate) fn planned(&self) -> f64 {
        self.margin + self.tuning.plan_epsilon
    }

    /// Clearance of the tool at p to obstacle o and the outward direction.
    pub(crate) fn clearance(&self, o: &SceneObstacle, p: &V3) -> (f64, V3) {
        let (d, n) = o.geom.signed_point(p);
        (d - self.r, n)
    }

    /// The clearance of the tool at p to o when p lies inside o grown by
    /// tool radius + margin (with a slack of 1e-9 m for rounding), else
    /// None. A start or goal inside fails every answer.
    pub(crate) fn inside_grown(&self, o: &SceneObstacle, p: &V3) -> Option<f64> {
        let (c, _) = self.clearance(o, p);
        (c < self.margin - 1e-9).then_some(c)
    }

    /// Unit directions across the tangent t to try as push directions.
    pub(crate) fn across(&self, t: &V3) -> Vec<V3> {
        if self.dim == 2 {
            let p = V3::new(-t.y, t.x, 0.0);
            vec![p, -p]
        } else {
            // orthonormal basis of the plane ⊥ t, 12 directions
            let a = if t.x.abs() < 0.9 { V3::x() } else { V3::y() };
            let u = t.cross(&a).normalize();
            let w = t.cross(&u);
            (0..12)
                .map(|k| {
                    let th = k as f64 * std::f64::consts::TAU / 12.0;
                    u * th.cos() + w * th.sin()
                })
                .collect()
        }
    }
}
