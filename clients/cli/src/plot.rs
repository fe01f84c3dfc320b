//! `lfd plot`: a hand-written SVG of a skill in its scene — demonstrations,
//! the GMM's component ellipses (paper sec. 4.1, Eq. 22-23: centre μ_s, axes
//! from the eigen-decomposition of Σ_ss scaled by the confidence, orientation
//! φ of the largest eigenvector), the unadjusted GMR reference, the
//! reproduction and the obstacles. PNG is rendered from the same SVG with
//! resvg. 3-D scenes are drawn as their x-y projection.
use crate::scen::Scenario;
use anyhow::{Context, Result, bail};
use lfd_plan::{Obstacle, Reproduction, Shape};
use lfd_proto::v1 as pb;
use std::fmt::Write as _;
use std::path::Path;

type P2 = [f64; 2];

/// A component ellipse in the x-y plane.
#[derive(Debug, Clone)]
pub struct Ellipse {
    /// Centre.
    pub center: P2,
    /// Semi-axes (major, minor), metres.
    pub axes: P2,
    /// Orientation of the major axis, radians.
    pub angle: f64,
}

/// Everything that can be drawn.
#[derive(Debug, Clone, Default)]
pub struct Figure {
    /// Title.
    pub title: String,
    /// Demonstrations (x-y).
    pub demos: Vec<Vec<P2>>,
    /// Component ellipses.
    pub ellipses: Vec<Ellipse>,
    /// Indices of adjusted components (drawn highlighted).
    pub adjusted: Vec<usize>,
    /// Where each adjusted component's centre moved to (x-y), when the
    /// answer says: the ellipse is drawn there, its original dashed.
    pub moved: Vec<(usize, P2)>,
    /// Reference (no obstacles).
    pub reference: Vec<P2>,
    /// Reproduction.
    pub trajectory: Vec<P2>,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Confidence scale of the ellipses, standard deviations.
    pub confidence: f64,
    /// Whether the reproduction succeeded.
    pub success: Option<bool>,
    /// 3-D scene projected to x-y.
    pub projected: bool,
    /// What a simulated robot executed in a moving scenario's closed loop.
    pub executed: Vec<P2>,
    /// The moving obstacles where their motion ends (drawn faint).
    pub ghosts: Vec<Obstacle>,
    /// The path of each moving obstacle's centre over its motion.
    pub obstacle_paths: Vec<Vec<P2>>,
    /// Per moving obstacle, the instant of its closest approach to the
    /// executed motion: the obstacle then, the robot then, and the time.
    pub closest: Vec<(Obstacle, P2, f64)>,
}

fn xy(p: &[f64]) -> P2 {
    [p[0], p.get(1).copied().unwrap_or(0.0)]
}

/// The x-y ellipse of one component at `confidence` standard deviations
/// (Eq. 22-23 on the spatial block Σ_ss; for 3-D, its x-y marginal).
pub fn component_ellipse(c: &pb::Component, dim: usize, confidence: f64) -> Option<Ellipse> {
    let n = dim + 1;
    if c.mean.len() != n || c.covariance.len() != n * n {
        return None;
    }
    let (a, b, d) = (
        c.covariance[n + 1],
        c.covariance[n + 2],
        c.covariance[2 * n + 2],
    );
    // Eigenvalues of [[a, b], [b, d]].
    let tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d).powi(2) + b * b).sqrt();
    let (l1, l2) = (tr + disc, (tr - disc).max(0.0));
    let angle = 0.5 * (2.0 * b).atan2(a - d);
    Some(Ellipse {
        center: [c.mean[1], c.mean[2]],
        axes: [confidence * l1.max(0.0).sqrt(), confidence * l2.sqrt()],
        angle,
    })
}

impl Figure {
    /// Builds a figure from whatever is available.
    pub fn from_parts(
        sc: Option<&Scenario>,
        model: Option<&pb::Model>,
        repro: Option<&Reproduction>,
        confidence: f64,
    ) -> Self {
        let mut f = Figure {
            confidence,
            ..Default::default()
        };
        if let Some(sc) = sc {
            f.title = sc.name.clone();
            f.projected = sc.dimension == 3;
            f.demos = sc
                .demonstrations
                .iter()
                .map(|(_, rows)| rows.iter().map(|r| xy(&r[1..])).collect())
                .collect();
            f.obstacles = sc.obstacles.clone();
        }
        if let Some(m) = model {
            let dim = m.dimension.max(2) as usize;
            f.projected |= dim == 3;
            f.ellipses = m
                .components
                .iter()
                .filter_map(|c| component_ellipse(c, dim, confidence))
                .collect();
        }
        if let Some(r) = repro {
            f.reference = r.reference.iter().map(|w| xy(&w.position)).collect();
            f.trajectory = r.trajectory.iter().map(|w| xy(&w.position)).collect();
            f.adjusted = r.verification.adjusted_components.clone();
            f.moved = f
                .adjusted
                .iter()
                .zip(&r.verification.adjusted_means)
                .filter(|(_, m)| !m.is_empty())
                .map(|(&i, m)| (i, xy(m)))
                .collect();
            f.success = Some(r.verification.success);
        }
        f
    }

    /// The figure of a `scenario run`: for a moving scenario the obstacles
    /// are drawn where they start (solid) and where their motion ends
    /// (faint), with the paths of their centres, and the executed motion
    /// beside the plan at t = 0.
    pub fn of_run(sc: &Scenario, run: &crate::scen::ScenarioRun, confidence: f64) -> Self {
        let mut f = Self::from_parts(Some(sc), run.model.as_ref(), Some(&run.repro), confidence);
        let Some(cl) = &run.closed_loop else {
            return f;
        };
        f.executed = cl.executed.iter().map(|(_, p)| xy(p)).collect();
        let end = sc.motion_end();
        for (i, m) in sc.motions.iter().enumerate() {
            let Some(m) = m else { continue };
            f.ghosts.push(sc.obstacles_at(end)[i].clone());
            let c = obstacle_centre(&sc.obstacles[i]);
            let gap = |(t, p): &(f64, Vec<f64>)| {
                let o = m.offset_at(*t);
                let q = xy(p);
                (q[0] - c[0] - o[0]).hypot(q[1] - c[1] - o[1])
            };
            if let Some(e) = cl.executed.iter().min_by(|a, b| gap(a).total_cmp(&gap(b))) {
                f.closest
                    .push((sc.obstacles_at(e.0)[i].clone(), xy(&e.1), e.0));
            }
            f.obstacle_paths.push(
                m.entries()
                    .iter()
                    .map(|e| [c[0] + e.offset[0], c[1] + e.offset[1]])
                    .collect(),
            );
        }
        f
    }

    /// Replaces the obstacles.
    pub fn set_obstacles(&mut self, o: &[Obstacle]) {
        self.obstacles = o.to_vec();
    }

    fn bounds(&self) -> (P2, P2) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut add = |p: P2, r: f64| {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k] - r);
                hi[k] = hi[k].max(p[k] + r);
            }
        };
        for d in &self.demos {
            d.iter().for_each(|&p| add(p, 0.0));
        }
        self.reference.iter().for_each(|&p| add(p, 0.0));
        self.trajectory.iter().for_each(|&p| add(p, 0.0));
        self.executed.iter().for_each(|&p| add(p, 0.0));
        for e in &self.ellipses {
            add(e.center, e.axes[0]);
        }
        for (i, c) in &self.moved {
            add(*c, self.ellipses.get(*i).map_or(0.0, |e| e.axes[0]));
        }
        for o in self.obstacles.iter().chain(&self.ghosts) {
            match &o.shape {
                Shape::Sphere { center, radius } => add(xy(center), *radius),
                Shape::Box {
                    center,
                    half_extents,
                    ..
                } => add(
                    xy(center),
                    half_extents.iter().map(|h| h * h).sum::<f64>().sqrt(),
                ),
                Shape::Capsule { a, b, radius } => {
                    add(xy(a), *radius);
                    add(xy(b), *radius);
                }
                Shape::ConvexHull { points } => points.iter().for_each(|p| add(xy(p), 0.0)),
            }
        }
        if !lo[0].is_finite() {
            return ([0.0, 0.0], [0.1, 0.1]);
        }
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3);
        let pad = 0.06 * span;
        // Square view: centre the smaller extent.
        let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        let h = span / 2.0 + pad;
        ([c[0] - h, c[1] - h], [c[0] + h, c[1] + h])
    }

    /// Renders the SVG text.
    pub fn to_svg(&self) -> String {
        const W: f64 = 800.0;
        const M: f64 = 60.0; // margin for axes and legend
        let (lo, hi) = self.bounds();
        let s = (W - 2.0 * M) / (hi[0] - lo[0]);
        let px = |p: P2| -> (f64, f64) { (M + (p[0] - lo[0]) * s, W - M - (p[1] - lo[1]) * s) };
        let poly = |pts: &[P2]| -> String {
            pts.iter()
                .map(|&p| {
                    let (x, y) = px(p);
                    format!("{x:.2},{y:.2}")
                })
                .collect::<Vec<_>>()
                .join(" ")
        };
        let mut o = String::new();
        let _ = writeln!(
            o,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{h}" viewBox="0 0 {W} {h}" font-family="DejaVu Sans, Arial, sans-serif">"#,
            h = W + 50.0
        );
        let _ = writeln!(
            o,
            r#"<rect x="0" y="0" width="{W}" height="{}" fill="white"/>"#,
            W + 50.0
        );
        // Frame and ticks (millimetres).
        let _ = writeln!(
            o,
            r##"<rect x="{M}" y="{M}" width="{w}" height="{w}" fill="none" stroke="#888" stroke-width="1"/>"##,
            w = W - 2.0 * M
        );
        let step = nice_step((hi[0] - lo[0]) / 6.0);
        for k in 0..2 {
            let mut v = (lo[k] / step).ceil() * step;
            while v <= hi[k] {
                let (x, y) = if k == 0 {
                    px([v, lo[1]])
                } else {
                    px([lo[0], v])
                };
                let label = match format!("{:.0}", v * 1e3) {
                    z if z == "-0" => "0".to_string(),
                    l => l,
                };
                if k == 0 {
                    let _ = writeln!(
                        o,
                        r##"<line x1="{x:.1}" y1="{y:.1}" x2="{x:.1}" y2="{:.1}" stroke="#888"/><text x="{x:.1}" y="{:.1}" font-size="12" text-anchor="middle" fill="#444">{label}</text>"##,
                        y + 5.0,
                        y + 20.0
                    );
                } else {
                    let _ = writeln!(
                        o,
                        r##"<line x1="{x:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#888"/><text x="{:.1}" y="{:.1}" font-size="12" text-anchor="end" fill="#444">{label}</text>"##,
                        x - 5.0,
                        x - 8.0,
                        y + 4.0
                    );
                }
                v += step;
            }
        }
        let _ = writeln!(
            o,
            r##"<text x="{:.1}" y="{:.1}" font-size="13" text-anchor="middle" fill="#444">x (mm){}</text>"##,
            W / 2.0,
            W - M + 38.0,
            if self.projected {
                " — x-y projection of a 3-D scene"
            } else {
                ""
            }
        );
        let _ = writeln!(
            o,
            r##"<text x="16" y="{:.1}" font-size="13" fill="#444" transform="rotate(-90 16 {:.1})" text-anchor="middle">y (mm)</text>"##,
            W / 2.0,
            W / 2.0
        );
        // Clip the drawing to the frame.
        let _ = writeln!(
            o,
            r#"<defs><clipPath id="frame"><rect x="{M}" y="{M}" width="{w}" height="{w}"/></clipPath></defs><g clip-path="url(#frame)">"#,
            w = W - 2.0 * M
        );
        // Obstacles: where moving ones end (faint, unlabelled), their
        // centres' paths, then every obstacle where it starts.
        const SOLID: &str =
            r##"fill="#d62728" fill-opacity="0.35" stroke="#a01010" stroke-width="1.5""##;
        const FAINT: &str = r##"fill="#d62728" fill-opacity="0.10" stroke="#a01010" stroke-width="1" stroke-dasharray="4 3""##;
        const CLOSEST: &str =
            r##"fill="none" stroke="#ff7f0e" stroke-width="1.6" stroke-dasharray="5 2""##;
        let drawn = self
            .ghosts
            .iter()
            .map(|o| (o, FAINT, false))
            .chain(self.closest.iter().map(|c| (&c.0, CLOSEST, false)))
            .chain(self.obstacles.iter().map(|o| (o, SOLID, true)));
        for path in &self.obstacle_paths {
            let _ = writeln!(
                o,
                r##"<polyline points="{}" fill="none" stroke="#a01010" stroke-width="1.2" stroke-dasharray="2 3"/>"##,
                poly(path)
            );
            if let Some(&last) = path.last() {
                let (x, y) = px(last);
                let _ = writeln!(
                    o,
                    r##"<circle cx="{x:.1}" cy="{y:.1}" r="2.5" fill="#a01010"/>"##
                );
            }
        }
        for (ob, style, label) in drawn {
            let label_at: P2 = match &ob.shape {
                Shape::Sphere { center, radius } => {
                    let (x, y) = px(xy(center));
                    let _ = writeln!(
                        o,
                        r#"<circle cx="{x:.2}" cy="{y:.2}" r="{:.2}" {style}/>"#,
                        radius * s
                    );
                    xy(center)
                }
                Shape::Box {
                    center,
                    half_extents,
                    yaw,
                    orientation,
                } => {
                    let corners = box_corners_xy(center, half_extents, *yaw, *orientation);
                    let hull = convex_hull(&corners);
                    let _ = writeln!(o, r#"<polygon points="{}" {style}/>"#, poly(&hull));
                    xy(center)
                }
                Shape::Capsule { a, b, radius } => {
                    let (x1, y1) = px(xy(a));
                    let (x2, y2) = px(xy(b));
                    let _ = writeln!(
                        o,
                        r##"<line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" stroke="#d62728" stroke-opacity="0.45" stroke-width="{:.2}" stroke-linecap="round"/>"##,
                        2.0 * radius * s
                    );
                    [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]
                }
                Shape::ConvexHull { points } => {
                    let pts: Vec<P2> = points.iter().map(|p| xy(p)).collect();
                    let hull = convex_hull(&pts);
                    let _ = writeln!(o, r#"<polygon points="{}" {style}/>"#, poly(&hull));
                    let n = pts.len().max(1) as f64;
                    [
                        pts.iter().map(|p| p[0]).sum::<f64>() / n,
                        pts.iter().map(|p| p[1]).sum::<f64>() / n,
                    ]
                }
            };
            if !label {
                continue;
            }
            let (x, y) = px(label_at);
            let _ = writeln!(
                o,
                r##"<text x="{x:.1}" y="{:.1}" font-size="12" text-anchor="middle" fill="#600">{}</text>"##,
                y + 4.0,
                xml(&ob.id)
            );
        }
        // Ellipses: an adjusted component where it moved to, its original
        // as a dashed outline joined to it.
        for (i, e) in self.ellipses.iter().enumerate() {
            let adj = self.adjusted.contains(&i);
            let moved = self.moved.iter().find(|(k, _)| *k == i).map(|(_, c)| *c);
            let (fill, stroke) = if adj {
                ("#ff7f0e", "#c05000")
            } else {
                ("#1f77b4", "#1f4f84")
            };
            let (rx, ry, rot) = (
                (e.axes[0] * s).max(0.5),
                (e.axes[1] * s).max(0.5),
                -e.angle.to_degrees(),
            );
            let (x0, y0) = px(e.center);
            let (x, y) = match moved {
                Some(c) => {
                    let (x, y) = px(c);
                    let _ = writeln!(
                        o,
                        r#"<ellipse cx="{x0:.2}" cy="{y0:.2}" rx="{rx:.2}" ry="{ry:.2}" transform="rotate({rot:.3} {x0:.2} {y0:.2})" fill="none" stroke="{stroke}" stroke-opacity="0.6" stroke-width="1" stroke-dasharray="3 3"/>"#
                    );
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x0:.2}" y1="{y0:.2}" x2="{x:.2}" y2="{y:.2}" stroke="{stroke}" stroke-opacity="0.6" stroke-width="1"/>"#
                    );
                    (x, y)
                }
                None => (x0, y0),
            };
            let _ = writeln!(
                o,
                r#"<ellipse cx="{x:.2}" cy="{y:.2}" rx="{rx:.2}" ry="{ry:.2}" transform="rotate({rot:.3} {x:.2} {y:.2})" fill="{fill}" fill-opacity="0.18" stroke="{stroke}" stroke-width="1.2"/>"#
            );
            let _ = writeln!(
                o,
                r#"<text x="{x:.1}" y="{:.1}" font-size="11" text-anchor="middle" fill="{stroke}">{i}</text>"#,
                y - 4.0
            );
        }
        // Demonstrations.
        for d in &self.demos {
            let _ = writeln!(
                o,
                r##"<polyline points="{}" fill="none" stroke="#7f7f7f" stroke-width="1" stroke-opacity="0.8"/>"##,
                poly(d)
            );
        }
        if !self.reference.is_empty() {
            let _ = writeln!(
                o,
                r##"<polyline points="{}" fill="none" stroke="#000" stroke-width="1.6" stroke-dasharray="6 4"/>"##,
                poly(&self.reference)
            );
        }
        if !self.trajectory.is_empty() {
            let _ = writeln!(
                o,
                r##"<polyline points="{}" fill="none" stroke="#2ca02c" stroke-width="2.4"/>"##,
                poly(&self.trajectory)
            );
            let (x, y) = px(self.trajectory[0]);
            let _ = writeln!(
                o,
                r##"<circle cx="{x:.1}" cy="{y:.1}" r="5" fill="#2ca02c"/><text x="{:.1}" y="{:.1}" font-size="12">start</text>"##,
                x + 7.0,
                y + 4.0
            );
            let (x, y) = px(*self.trajectory.last().expect("non-empty"));
            let _ = writeln!(
                o,
                r##"<rect x="{:.1}" y="{:.1}" width="10" height="10" fill="#9467bd"/><text x="{:.1}" y="{:.1}" font-size="12">goal</text>"##,
                x - 5.0,
                y - 5.0,
                x + 8.0,
                y + 4.0
            );
        }
        if !self.executed.is_empty() {
            let _ = writeln!(
                o,
                r##"<polyline points="{}" fill="none" stroke="#1f77b4" stroke-width="1.3"/>"##,
                poly(&self.executed)
            );
        }
        for (_, robot, t) in &self.closest {
            let (x, y) = px(*robot);
            let _ = writeln!(
                o,
                r##"<circle cx="{x:.1}" cy="{y:.1}" r="3.5" fill="#ff7f0e"/><text x="{:.1}" y="{:.1}" font-size="11" fill="#c05000">closest at {t:.2} s</text>"##,
                x + 6.0,
                y - 6.0
            );
        }
        let _ = writeln!(o, "</g>");
        // Title and legend.
        let status = match self.success {
            Some(true) => " — verified: success",
            Some(false) => " — verified: FAILED",
            None => "",
        };
        let _ = writeln!(
            o,
            r##"<text x="{M}" y="30" font-size="16" font-weight="bold" fill="#222">{}{status}</text>"##,
            xml(&self.title)
        );
        let conf = format!("GMM components ({}σ)", self.confidence);
        let moving = !self.executed.is_empty();
        let mut legend: Vec<(&str, &str, &str)> = vec![
            ("#7f7f7f", "1", "demonstrations"),
            ("#1f77b4", "0.5", &conf),
            (
                "#ff7f0e",
                "0.5",
                if self.moved.is_empty() {
                    "adjusted components"
                } else {
                    "adjusted components (moved; dashed: before)"
                },
            ),
            ("#000", "1", "reference (no obstacles)"),
            (
                "#2ca02c",
                "1",
                if moving {
                    "plan at t = 0"
                } else {
                    "reproduction"
                },
            ),
            (
                "#d62728",
                "0.35",
                if moving {
                    "obstacles at t = 0"
                } else {
                    "obstacles"
                },
            ),
        ];
        if moving {
            legend.push(("#1f77b4", "1", "executed (closed loop)"));
            legend.push(("#d62728", "0.12", "where moving obstacles end"));
            legend.push(("#ff7f0e", "1", "closest approach"));
        }
        let mut lx = M;
        let mut ly = W + 8.0;
        for (c, op, t) in legend {
            let w = 34.0 + 7.2 * t.chars().count() as f64;
            if lx + w > W - 10.0 {
                lx = M;
                ly += 20.0;
            }
            let _ = writeln!(
                o,
                r##"<rect x="{lx:.1}" y="{:.1}" width="14" height="8" fill="{c}" fill-opacity="{op}"/><text x="{:.1}" y="{ly:.1}" font-size="12" fill="#222">{}</text>"##,
                ly - 9.0,
                lx + 18.0,
                xml(t)
            );
            lx += w;
        }
        o.push_str("</svg>\n");
        o
    }
}

/// A point inside an obstacle's x-y outline (its centre, or the mean of its
/// defining points), where its motion path is drawn from.
fn obstacle_centre(ob: &Obstacle) -> P2 {
    match &ob.shape {
        Shape::Sphere { center, .. } | Shape::Box { center, .. } => xy(center),
        Shape::Capsule { a, b, .. } => [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
        Shape::ConvexHull { points } => {
            let n = points.len().max(1) as f64;
            [
                points.iter().map(|p| p[0]).sum::<f64>() / n,
                points.iter().map(|p| p[1]).sum::<f64>() / n,
            ]
        }
    }
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    p * if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    }
}

fn box_corners_xy(center: &[f64], h: &[f64], yaw: f64, q: Option<[f64; 4]>) -> Vec<P2> {
    if center.len() == 2 {
        let (c, s) = (yaw.cos(), yaw.sin());
        return [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(sx, sy)| {
                let (x, y) = (sx * h[0], sy * h[1]);
                [center[0] + c * x - s * y, center[1] + s * x + c * y]
            })
            .collect();
    }
    let rot = q
        .map(|[x, y, z, w]| {
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
        })
        .unwrap_or_else(nalgebra::UnitQuaternion::identity);
    let mut out = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let v = rot * nalgebra::Vector3::new(sx * h[0], sy * h[1], sz * h[2]);
                out.push([center[0] + v.x, center[1] + v.y]);
            }
        }
    }
    out
}

/// Andrew's monotone chain.
fn convex_hull(pts: &[P2]) -> Vec<P2> {
    let mut p = pts.to_vec();
    p.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    if p.len() < 3 {
        return p;
    }
    let cross = |o: P2, a: P2, b: P2| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut lower: Vec<P2> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<P2> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Renders SVG text to PNG bytes with resvg.
pub fn svg_to_png(svg: &str) -> Result<Vec<u8>> {
    let mut opt = resvg::usvg::Options::default();
    opt.fontdb_mut().load_system_fonts();
    let tree = resvg::usvg::Tree::from_str(svg, &opt).context("internal SVG did not parse")?;
    let size = tree.size().to_int_size();
    let mut pix =
        resvg::tiny_skia::Pixmap::new(size.width(), size.height()).context("empty image")?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pix.as_mut(),
    );
    pix.encode_png().context("PNG encoding failed")
}

/// Writes the figure as SVG or PNG, chosen by the extension of `path`.
pub fn write(path: &Path, fig: &Figure) -> Result<()> {
    let svg = fig.to_svg();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let bytes = match ext.as_str() {
        "svg" => svg.into_bytes(),
        "png" => svg_to_png(&svg)?,
        _ => bail!(
            "{}: unknown image type; use a .svg or .png file name",
            path.display()
        ),
    };
    std::fs::write(path, bytes).with_context(|| format!("{}: cannot write", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_axes_follow_the_covariance() {
        // Σ_ss = diag(4, 1) rotated by 0: major axis along x, 2σ → 4 and 2.
        let c = pb::Component {
            weight: 1.0,
            mean: vec![0.5, 1.0, 2.0],
            covariance: vec![1.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 1.0],
        };
        let e = component_ellipse(&c, 2, 2.0).unwrap();
        assert!((e.axes[0] - 4.0).abs() < 1e-12 && (e.axes[1] - 2.0).abs() < 1e-12);
        assert!(e.angle.abs() < 1e-12);
        assert_eq!(e.center, [1.0, 2.0]);
    }

    #[test]
    fn hull_of_square_with_inner_point() {
        let h = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]);
        assert_eq!(h.len(), 4);
    }

    #[test]
    fn a_moved_component_is_drawn_where_it_moved_with_its_original_dashed() {
        let e = |c: P2| Ellipse {
            center: c,
            axes: [0.01, 0.005],
            angle: 0.0,
        };
        let f = Figure {
            ellipses: vec![e([0.0, 0.0]), e([0.05, 0.05])],
            adjusted: vec![1],
            moved: vec![(1, [0.05, 0.08])],
            trajectory: vec![[0.0, 0.0], [0.1, 0.1]],
            confidence: 2.0,
            ..Default::default()
        };
        let svg = f.to_svg();
        let dashed: Vec<&str> = svg
            .lines()
            .filter(|l| l.starts_with("<ellipse") && l.contains("stroke-dasharray"))
            .collect();
        assert_eq!(dashed.len(), 1, "one original outline");
        let filled: Vec<&str> = svg
            .lines()
            .filter(|l| l.starts_with("<ellipse") && l.contains("#ff7f0e"))
            .collect();
        assert_eq!(filled.len(), 1);
        // the filled one is 3 cm above its dashed original (y grows down)
        let cy = |l: &str| -> f64 {
            let a = l.find("cy=\"").unwrap() + 4;
            l[a..].split('"').next().unwrap().parse().unwrap()
        };
        assert!(cy(filled[0]) < cy(dashed[0]) - 1.0);
        assert!(svg.contains("moved; dashed: before"));
    }

    #[test]
    fn svg_renders_to_png() {
        let f = Figure {
            title: "t".into(),
            trajectory: vec![[0.0, 0.0], [0.1, 0.1]],
            reference: vec![[0.0, 0.0], [0.1, 0.1]],
            confidence: 2.0,
            ..Default::default()
        };
        let png = svg_to_png(&f.to_svg()).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
