//! Front view of the Sawyer along a table sweep beside a tall box, plain IK
//! ("before") and the null-space avoidance ("after"), as one SVG:
//! `cargo run --release -p lfd-plan --example whole_arm_side -- OUT.svg`.
//! Prints the clearances and the planning time (median of 15 plans).
use lfd_kinematics::nalgebra::{Point3, Vector3};
use lfd_kinematics::parry3d_f64::shape::TypedShape;
use lfd_kinematics::sawyer;
use lfd_plan::whole_arm::{ArmMode, ArmPlan, TaskFrame, WholeArm};
use lfd_plan::{Obstacle, Shape, Waypoint};
use std::fmt::Write;

const TABLE: [f64; 3] = [0.65, 0.0, 0.05];
const BOX_CENTER: [f64; 2] = [-0.02, -0.2];
const BOX_HALF: [f64; 2] = [0.1, 0.05];
const BOX_HEIGHT: f64 = 0.3;
const MARGIN: f64 = 0.02;

fn path() -> Vec<Waypoint> {
    (0..200)
        .map(|i| {
            let s = i as f64 / 199.0;
            Waypoint {
                t: 3.0 * s,
                position: vec![-0.15 + 0.25 * s, 0.0],
                ..Waypoint::default()
            }
        })
        .collect()
}

/// Projection onto the view plane, looking along the base x axis from the
/// front: horizontal = base −y, vertical = base z.
fn proj(p: &Vector3<f64>) -> (f64, f64) {
    (-p.y, p.z)
}

struct View {
    x0: f64,
    y0: f64,
    scale: f64,
}

impl View {
    fn px(&self, (x, z): (f64, f64)) -> (f64, f64) {
        (self.x0 + x * self.scale, self.y0 - z * self.scale)
    }
}

fn draw_arm(svg: &mut String, arm: &WholeArm, q: &[f64], v: &View, colour: &str, opacity: f64) {
    let shapes = arm.chain().collision_shapes(q).unwrap();
    for s in shapes {
        match s.shape.as_typed_shape() {
            TypedShape::Ball(b) => {
                let (cx, cy) = v.px(proj(&s.pose.translation.vector));
                let _ = write!(
                    svg,
                    r#"<circle cx="{cx:.1}" cy="{cy:.1}" r="{:.1}" fill="{colour}" fill-opacity="{opacity}" stroke="{colour}"/>"#,
                    b.radius * v.scale
                );
            }
            TypedShape::Cylinder(c) => {
                let a = s.pose * Point3::new(0.0, -c.half_height, 0.0);
                let b = s.pose * Point3::new(0.0, c.half_height, 0.0);
                let (ax, ay) = v.px(proj(&a.coords));
                let (bx, by) = v.px(proj(&b.coords));
                let _ = write!(
                    svg,
                    r#"<line x1="{ax:.1}" y1="{ay:.1}" x2="{bx:.1}" y2="{by:.1}" stroke="{colour}" stroke-opacity="{opacity}" stroke-width="{:.1}" stroke-linecap="round"/>"#,
                    2.0 * c.radius * v.scale
                );
            }
            _ => {}
        }
    }
}

fn panel(svg: &mut String, arm: &WholeArm, plan: &ArmPlan, v: &View, title: &str, colour: &str) {
    // The box, seen from the front: y extent by height.
    let (bx0, bz0) = v.px((
        -(TABLE[1] + BOX_CENTER[1] + BOX_HALF[1]),
        TABLE[2] + BOX_HEIGHT,
    ));
    let (bx1, bz1) = v.px((-(TABLE[1] + BOX_CENTER[1] - BOX_HALF[1]), TABLE[2]));
    let (tx0, ty) = v.px((-0.45, TABLE[2]));
    let (tx1, _) = v.px((0.45, TABLE[2]));
    let _ = write!(
        svg,
        r##"<line x1="{tx0:.1}" y1="{ty:.1}" x2="{tx1:.1}" y2="{ty:.1}" stroke="#444" stroke-width="2"/><rect x="{bx0:.1}" y="{bz0:.1}" width="{:.1}" height="{:.1}" fill="#d62728" fill-opacity="0.35" stroke="#d62728"/>"##,
        bx1 - bx0,
        bz1 - bz0
    );
    for (k, p) in plan.points.iter().enumerate() {
        if k % 40 == 0 || k == plan.points.len() - 1 {
            draw_arm(svg, arm, &p.positions, v, colour, 0.12);
        }
    }
    let (lx, ly) = v.px((-0.45, 0.85));
    let _ = write!(
        svg,
        r##"<text x="{lx:.1}" y="{ly:.1}" font-size="15" fill="#222">{title}</text><text x="{lx:.1}" y="{:.1}" font-size="13" fill="#222">closest link {} at {:.1} mm from the box{}</text>"##,
        ly + 18.0,
        plan.worst_link,
        plan.min_clearance * 1e3,
        if plan.success { "" } else { " (collision)" }
    );
}

fn main() {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "whole-arm-side.svg".into());
    let arm = WholeArm::new(
        sawyer::chain("right_hand").unwrap(),
        TaskFrame::Table {
            origin: TABLE,
            yaw: 0.0,
        },
        sawyer::NEUTRAL.to_vec(),
    )
    .unwrap();
    let obstacle = Obstacle {
        id: "tall-box".into(),
        shape: Shape::Box {
            center: BOX_CENTER.to_vec(),
            half_extents: BOX_HALF.to_vec(),
            yaw: 0.0,
            orientation: None,
        },
    };
    let path = path();
    let obs = [obstacle];
    let heights = [Some(BOX_HEIGHT)];
    let before = arm
        .plan(&path, &obs, &heights, MARGIN, ArmMode::Plain)
        .unwrap();
    // the median of 15 plans: one plan is too short to time alone
    let mut times = Vec::new();
    let mut after = None;
    for _ in 0..15 {
        let t = std::time::Instant::now();
        after = Some(
            arm.plan(&path, &obs, &heights, MARGIN, ArmMode::Avoid)
                .unwrap(),
        );
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let took = times[times.len() / 2];
    let after = after.expect("planned");
    println!(
        "plain IK: closest {} at {:.1} mm ({}); avoidance: closest {} at {:.1} mm ({}), tool tilt {:.4} deg, {:.1} ms for {} waypoints",
        before.worst_link,
        before.min_clearance * 1e3,
        if before.success { "ok" } else { "fails" },
        after.worst_link,
        after.min_clearance * 1e3,
        if after.success { "ok" } else { "fails" },
        after.max_tool_tilt.to_degrees(),
        took * 1e3,
        path.len()
    );
    let (w, h) = (1000.0, 520.0);
    let mut svg = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Arial, sans-serif"><rect width="{w}" height="{h}" fill="white"/>"#
    );
    let scale = 420.0;
    panel(
        &mut svg,
        &arm,
        &before,
        &View {
            x0: 250.0,
            y0: 470.0,
            scale,
        },
        "before: plain IK",
        "#1f77b4",
    );
    panel(
        &mut svg,
        &arm,
        &after,
        &View {
            x0: 750.0,
            y0: 470.0,
            scale,
        },
        "after: null-space avoidance",
        "#2ca02c",
    );
    let _ = write!(
        svg,
        r##"<text x="20" y="510" font-size="12" fill="#555">Front view (looking along the base x axis; base −y to the right, z up) of the Sawyer's collision primitives at every 40th of 200 waypoints; tool path on the table, box {:.2} m tall, margin {:.0} mm.</text></svg>"##,
        BOX_HEIGHT,
        MARGIN * 1e3
    );
    std::fs::write(&out, svg).unwrap();
    println!("wrote {out}");
}
