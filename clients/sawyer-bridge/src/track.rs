//! Tracking a skill while obstacles move (`--mode stream --obstacle-topic
//! NAME`): the skill service's `Track` stream is fed, every control period,
//! with the obstacles the markers on NAME describe now (their velocities are
//! estimated by the service) and the tool's commanded position; its latest
//! plan is turned into joints tick by tick.
//!
//! Each tick samples the latest plan at the live clock, maps the point to
//! the base frame and solves IK from the previous tick's joints (tool
//! pointing down), so the joints follow the task-space plan continuously;
//! a joint step beyond its velocity limit over the time since the previous
//! tick is clamped to it (and counted). The service splices every new plan
//! continuously onto the one executing, and when no collision-free
//! continuation exists its plan is a smooth stop; a stop that lasts longer
//! than the stop timeout ends the run with the robot's stop. The robot is
//! not enabled before the topic's first message has arrived.
use std::sync::{Arc, Mutex};
use std::time::Instant;

use lfd_kinematics::nalgebra::Vector3;
use lfd_kinematics::{Chain, IkOptions, IkTarget, OrientationTarget, sawyer};
use lfd_proto::v1 as pb;
use tokio::sync::mpsc;

use crate::markers::MarkerScene;
use crate::plan::{Table, to_base_frame};
use crate::ros::{Live, LiveStep};

/// Control period of the stream, seconds.
const DT: f64 = 0.01;

/// The longest interval one joint step is allowed to cover, seconds (a
/// longer stall does not license a larger jump).
const MAX_GAP: f64 = 0.05;

/// What the Track task last received.
#[derive(Default)]
struct Shared {
    /// The latest plan, task frame: `(t, position)` one per period.
    plan: Vec<(f64, Vec<f64>)>,
    status: i32,
    stopped: bool,
    error: Option<String>,
    latencies: Vec<f64>,
    min_predicted_clearance: f64,
    superseded: u64,
    slowed: usize,
    replanned: usize,
}

/// Figures of a tracking run (printed with the report).
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrackSummary {
    /// Scene updates answered.
    pub answers: usize,
    /// Round trip per update (tick → answer), seconds: median and 99th percentile.
    pub latency_p50_s: f64,
    /// See `latency_p50_s`.
    pub latency_p99_s: f64,
    /// Updates the service coalesced away.
    pub superseded: u64,
    /// Ticks whose joint step was clamped to a velocity limit.
    pub clamped_ticks: usize,
    /// Answers slower than the skill's nominal speed (slowing, waiting or stopping).
    pub slowed_answers: usize,
    /// Answers whose path was re-planned around the static obstacles.
    pub replanned_paths: usize,
    /// Smallest clearance to the predicted obstacles over the answers, metres.
    pub min_predicted_clearance: f64,
    /// Obstacles seen on the topic at the end.
    pub obstacles: usize,
    /// Markers skipped (not solids, other frames, bad numbers), with why.
    pub skipped_markers: Vec<String>,
}

/// The live source of `--obstacle-topic` (see the module docs).
pub struct Tracking {
    topic: String,
    scene: Arc<Mutex<MarkerScene>>,
    shared: Arc<Mutex<Shared>>,
    ticks: mpsc::Sender<(f64, Vec<f64>)>,
    chain: Chain,
    table: Option<Table>,
    orientation: OrientationTarget,
    /// Largest joint speed, rad/s (the limits × the speed ratio).
    max_rate: Vec<f64>,
    /// The previous tick: its live time and joints.
    last: Option<(f64, Vec<f64>)>,
    stop_timeout: f64,
    first_markers_within: f64,
    stopped_since: Option<f64>,
    clamped: usize,
    /// The first plan's first point, base frame (where the approach goes).
    pub start: Vector3<f64>,
}

fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1]
}

/// The plan's position at live time `t`, linear between its points (held
/// before the first and after the last).
fn plan_at(plan: &[(f64, Vec<f64>)], t: f64) -> Vec<f64> {
    let k = plan.partition_point(|(pt, _)| *pt <= t);
    if k == 0 {
        return plan[0].1.clone();
    }
    if k == plan.len() {
        return plan[k - 1].1.clone();
    }
    let ((ta, a), (tb, b)) = (&plan[k - 1], &plan[k]);
    let s = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
    a.iter().zip(b).map(|(a, b)| a + s * (b - a)).collect()
}

/// Bounds each joint's step from `last` to `rate × elapsed` (elapsed capped
/// at [`MAX_GAP`]); true when a joint was clamped.
fn clamp_step(q: &mut [f64], last: &[f64], rate: &[f64], elapsed: f64) -> bool {
    let elapsed = elapsed.clamp(0.0, MAX_GAP);
    let mut clamped = false;
    for ((qi, li), rate) in q.iter_mut().zip(last).zip(rate) {
        let (d, m) = (*qi - li, rate * elapsed);
        if d.abs() > m {
            *qi = li + d.signum() * m;
            clamped = true;
        }
    }
    clamped
}

fn plan_of(a: &pb::TrackResponse) -> Vec<(f64, Vec<f64>)> {
    a.trajectory
        .iter()
        .map(|w| (w.t, w.position.clone()))
        .collect()
}

impl Tracking {
    /// Opens the Track stream for skill `open.name` (the obstacles come from
    /// the topic, so it opens with none) and starts the task that feeds it.
    #[allow(clippy::too_many_arguments)]
    pub async fn open(
        client: &mut pb::skill_service_client::SkillServiceClient<tonic::transport::Channel>,
        open: pb::TrackOpen,
        topic: &str,
        base_frame: &str,
        chain: Chain,
        table: Option<Table>,
        orientation: OrientationTarget,
        speed_ratio: f64,
        stop_timeout: f64,
        first_markers_within: f64,
    ) -> Result<Self, String> {
        let name = open.name.clone();
        let (tx, rx) = mpsc::channel::<pb::TrackRequest>(4);
        tx.send(pb::TrackRequest {
            request: Some(pb::track_request::Request::Open(open)),
        })
        .await
        .map_err(|_| "Track: the stream closed".to_string())?;
        let mut answers = client
            .track(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .map_err(|s| format!("Track {name}: {}: {}", s.code(), s.message()))?
            .into_inner();
        let first = answers
            .message()
            .await
            .map_err(|s| format!("Track {name}: {}: {}", s.code(), s.message()))?
            .ok_or_else(|| format!("Track {name}: the stream ended before the first plan"))?;
        let plan = plan_of(&first);
        let p0 = plan
            .first()
            .map(|p| p.1.clone())
            .ok_or_else(|| format!("Track {name}: the first plan is empty"))?;
        let start = to_base_frame(&[p0], table)?[0];
        let shared = Arc::new(Mutex::new(Shared {
            plan,
            status: first.status,
            min_predicted_clearance: f64::INFINITY,
            ..Default::default()
        }));
        let scene = Arc::new(Mutex::new(MarkerScene::new(base_frame)));
        let (ticks, mut tick_rx) = mpsc::channel::<(f64, Vec<f64>)>(1);
        {
            let shared = shared.clone();
            let scene = scene.clone();
            tokio::spawn(async move {
                while let Some((t, position)) = tick_rx.recv().await {
                    let obstacles: Vec<pb::Obstacle> = scene
                        .lock()
                        .expect("lock")
                        .obstacles(table)
                        .iter()
                        .map(crate::obstacles::to_pb)
                        .collect();
                    let sent = Instant::now();
                    let update = pb::TrackRequest {
                        request: Some(pb::track_request::Request::Update(pb::SceneUpdate {
                            t,
                            obstacles,
                            velocities: vec![],
                            position,
                        })),
                    };
                    if tx.send(update).await.is_err() {
                        break;
                    }
                    let answer = answers.message().await;
                    let mut s = shared.lock().expect("lock");
                    match answer {
                        Ok(Some(a)) => {
                            s.latencies.push(sent.elapsed().as_secs_f64());
                            s.min_predicted_clearance =
                                s.min_predicted_clearance.min(a.predicted_clearance);
                            s.superseded += u64::from(a.superseded);
                            s.slowed += usize::from(
                                a.rate < 1.0
                                    && !a.trajectory.is_empty()
                                    && a.status != pb::TrackStatus::Arrived as i32,
                            );
                            s.replanned += usize::from(a.replanned_path);
                            if !a.trajectory.is_empty() {
                                s.plan = plan_of(&a);
                            }
                            s.status = a.status;
                            s.stopped = a.stopped;
                        }
                        Ok(None) => {
                            s.error = Some("Track: the service ended the stream".into());
                            break;
                        }
                        Err(st) => {
                            s.error = Some(format!("Track: {}: {}", st.code(), st.message()));
                            break;
                        }
                    }
                }
            });
        }
        let max_rate = chain
            .limits()
            .iter()
            .map(|l| l.velocity * speed_ratio.max(0.0))
            .collect();
        Ok(Self {
            topic: topic.to_string(),
            scene,
            shared,
            ticks,
            chain,
            table,
            orientation,
            max_rate,
            last: None,
            stop_timeout,
            first_markers_within,
            stopped_since: None,
            clamped: 0,
            start,
        })
    }

    /// The run's figures so far.
    pub fn summary(&self) -> TrackSummary {
        let s = self.shared.lock().expect("lock");
        let scene = self.scene.lock().expect("lock");
        TrackSummary {
            answers: s.latencies.len(),
            latency_p50_s: percentile(&s.latencies, 0.5),
            latency_p99_s: percentile(&s.latencies, 0.99),
            superseded: s.superseded,
            clamped_ticks: self.clamped,
            slowed_answers: s.slowed,
            replanned_paths: s.replanned,
            min_predicted_clearance: if s.min_predicted_clearance.is_finite() {
                s.min_predicted_clearance
            } else {
                1e9
            },
            obstacles: scene.obstacles(None).len(),
            skipped_markers: scene
                .skipped
                .iter()
                .map(|(k, why)| format!("{k}: {why}"))
                .collect(),
        }
    }
}

impl Live for Tracking {
    fn markers(&self) -> (String, Arc<Mutex<MarkerScene>>) {
        (self.topic.clone(), self.scene.clone())
    }

    fn first_markers_within(&self) -> f64 {
        self.first_markers_within
    }

    fn step(&mut self, t: f64, q0: &[f64]) -> LiveStep {
        let (point, status, stopped) = {
            let s = self.shared.lock().expect("lock");
            if let Some(e) = &s.error {
                return LiveStep::Failed(e.clone());
            }
            (plan_at(&s.plan, t), s.status, s.stopped)
        };
        // the service gets the tick and the commanded tool position; when it
        // is still busy with the previous tick this one is dropped
        let _ = self.ticks.try_send((t, point.clone()));
        let target = match to_base_frame(&[point], self.table) {
            Ok(p) => IkTarget {
                position: p[0],
                orientation: self.orientation,
            },
            Err(e) => return LiveStep::Failed(e),
        };
        let (last_t, last) = self.last.clone().unwrap_or_else(|| (t - DT, q0.to_vec()));
        let opts = IkOptions {
            rest: None,
            ..IkOptions::default()
        };
        let mut q = match self.chain.ik(&target, &last, &opts) {
            Ok(sol) => sol.q,
            Err(e) => return LiveStep::Failed(format!("IK at t = {t:.2} s: {e}")),
        };
        // The step is bounded by the time since the previous command, not by a
        // nominal period: ticks are stamped with the time they sample, so a late
        // tick followed by a punctual one is a short interval.
        let clamped = clamp_step(&mut q, &last, &self.max_rate, t - last_t);
        self.clamped += usize::from(clamped);
        self.last = Some((t, q.clone()));
        if status == pb::TrackStatus::Arrived as i32 && !clamped {
            return LiveStep::Arrived(q);
        }
        if stopped {
            let since = *self.stopped_since.get_or_insert(t);
            if t - since > self.stop_timeout {
                return LiveStep::Failed(format!(
                    "no collision-free continuation for {:.1} s: the robot stopped short of the goal",
                    self.stop_timeout
                ));
            }
        } else {
            self.stopped_since = None;
        }
        LiveStep::Joints(q)
    }
}

/// The tool orientation the bridge uses (pointing down; about its axis as
/// the table's yaw, or free).
pub fn tool_orientation(free_yaw: bool, yaw: f64) -> OrientationTarget {
    if free_yaw {
        OrientationTarget::Axis {
            tool_axis: Vector3::z(),
            direction: -Vector3::z(),
        }
    } else {
        OrientationTarget::Full(sawyer::tool_down(yaw))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_is_sampled_between_its_points() {
        let plan = vec![(1.0, vec![0.0, 0.0]), (1.01, vec![0.01, -0.02])];
        assert_eq!(plan_at(&plan, 0.5), vec![0.0, 0.0]);
        assert_eq!(plan_at(&plan, 2.0), vec![0.01, -0.02]);
        let mid = plan_at(&plan, 1.0025);
        assert!((mid[0] - 0.0025).abs() < 1e-12 && (mid[1] + 0.005).abs() < 1e-12);
    }

    #[test]
    fn a_short_interval_allows_a_short_step() {
        // a late tick followed by a punctual one: 4 ms apart, not 10
        let (rate, last) = (vec![1.0, 2.0], vec![0.0, 0.0]);
        let mut q = vec![0.0095, -0.0019];
        assert!(clamp_step(&mut q, &last, &rate, 0.004));
        assert!((q[0] - 0.004).abs() < 1e-15, "{q:?}");
        assert!((q[1] + 0.0019).abs() < 1e-15, "{q:?}");
        // a long stall does not license a jump
        let mut q = vec![1.0, 0.0];
        assert!(clamp_step(&mut q, &last, &rate, 2.0));
        assert!((q[0] - MAX_GAP).abs() < 1e-15, "{q:?}");
        // a step within the bound is kept as it is
        let mut q = vec![0.009, 0.0];
        assert!(!clamp_step(&mut q, &last, &rate, 0.01));
        assert_eq!(q, vec![0.009, 0.0]);
    }
}
