#!/usr/bin/python3
"""A fake Rethink Sawyer for end-to-end tests of sawyer-bridge (rospy).

Speaks the driver's topics (shared/robots/sawyer/README.md):
  publishes /robot/joint_states (100 Hz, with an extra head_pan joint) and /robot/state;
  honours /robot/set_super_enable (Bool) and /robot/set_super_stop (Empty);
  executes intera_core_msgs/JointCommand on /robot/limb/right/joint_command (POSITION mode)
  and serves control_msgs/FollowJointTrajectory on /robot/limb/right/follow_joint_trajectory
  (actionlib SimpleActionServer; cubic Hermite between points, like the Intera server);
  an e-stop can be injected with std_msgs/Empty on /fake/estop;
  with --markers-topic and --marker-path it publishes a moving obstacle as a
  visualization_msgs/MarkerArray (one SPHERE marker in the base frame, 50 Hz), moving
  linearly once the first joint command has arrived.
Joints follow the commands but never faster than the real velocity limits nor beyond the
position limits; every command that asks for more is counted as a violation. The record
(max commanded velocity / limit, violations, final joints, ...) is written as JSON to
--record FILE every 0.1 s and on exit.

Control_msgs and intera_core_msgs are not packaged by Debian: their Python modules are
generated with genpy from --msgs DIR (clients/sawyer-bridge/msgs) into a temp dir first.
"""
import argparse
import glob
import json
import os
import sys
import tempfile
import threading
import time

NAMES = ["right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6"]
LOWER = [-3.0503, -3.8095, -3.0426, -3.0439, -2.9761, -2.9761, -4.7124]
UPPER = [3.0503, 2.2736, 3.0426, 3.0439, 2.9761, 2.9761, 4.7124]
VLIM = [1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545]
NEUTRAL = [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161]


def generate_messages(msgdir, out):
    """genpy: control_msgs (with the action's expanded messages) and intera_core_msgs."""
    from genpy.generator import MsgGenerator
    from genpy.generate_initpy import write_modules

    search = {
        "std_msgs": [os.path.join(msgdir, "std_msgs", "msg")],
        "actionlib_msgs": [os.path.join(msgdir, "actionlib_msgs", "msg")],
        "trajectory_msgs": [os.path.join(msgdir, "trajectory_msgs", "msg")],
        "sensor_msgs": [os.path.join(msgdir, "sensor_msgs", "msg")],
        "control_msgs": [os.path.join(msgdir, "control_msgs", "msg"), os.path.join(msgdir, "control_msgs", "expanded")],
        "intera_core_msgs": [os.path.join(msgdir, "intera_core_msgs", "msg")],
    }
    for pkg in ["control_msgs", "intera_core_msgs"]:
        files = sorted(f for d in search[pkg] for f in glob.glob(os.path.join(d, "*.msg")))
        od = os.path.join(out, pkg, "msg")
        os.makedirs(od, exist_ok=True)
        rc = MsgGenerator().generate_messages(pkg, files, od, search)
        if rc:
            raise SystemExit("genpy failed for %s" % pkg)
        write_modules(od)
        open(os.path.join(out, pkg, "__init__.py"), "w").close()
    sys.path.insert(0, out)


def hermite(p0, p1, v0, v1, h, t):
    d = p1 - p0
    a2 = (3.0 * d / h - 2.0 * v0 - v1) / h
    a3 = (-2.0 * d / h + v0 + v1) / (h * h)
    return p0 + v0 * t + a2 * t * t + a3 * t * t * t, v0 + 2.0 * a2 * t + 3.0 * a3 * t * t


class FakeSawyer:
    def __init__(self, args):
        import rospy
        from std_msgs.msg import Bool, Empty
        from sensor_msgs.msg import JointState
        from intera_core_msgs.msg import JointCommand, RobotAssemblyState
        from control_msgs.msg import FollowJointTrajectoryAction
        import actionlib

        self.rospy = rospy
        self.JointState = JointState
        self.RobotAssemblyState = RobotAssemblyState
        self.lock = threading.Lock()
        self.q = list(NEUTRAL)
        self.head_pan = 0.1
        self.enabled = False
        self.stopped = False
        self.estop = False
        self.cmd = None  # (receipt time, positions by our joint order)
        self.prev_cmd = None  # (stamp, positions)
        self.traj = None  # (start time, points) while a goal runs
        self.record_path = args.record
        self.estop_file = args.estop_file
        self.rec = {
            "max_velocity_ratio": 0.0,  # max |commanded velocity| / limit over all joints
            "max_velocity": [0.0] * 7,
            "velocity_limit": VLIM,
            "velocity_violations": 0,
            "position_violations": 0,
            "command_jumps": 0,  # a stream starting > 0.2 rad away from the joints
            "tracking_clamps": 0,
            "commands_received": 0,
            "goals_received": 0,
            "goals_succeeded": 0,
            "goals_aborted": 0,
            "enable_received": 0,
            "stop_received": 0,
            "estopped": False,
            "final_joints": {},
            # with --marker-path: commanded joints every 20 ms and the marker's centre then,
            # both on the clock of the first joint command
            "commanded": [],
            "marker_radius": 0.0,
        }
        self.first_cmd = None
        self.marker_path = [float(x) for x in args.marker_path.split(",")] if args.marker_path else None
        self.marker_pub = None
        if args.markers_topic and self.marker_path:
            from visualization_msgs.msg import MarkerArray
            self.marker_pub = rospy.Publisher(args.markers_topic, MarkerArray, queue_size=10)
            self.rec["marker_radius"] = self.marker_path[7]
        rospy.init_node("fake_sawyer")
        self.js_pub = rospy.Publisher("/robot/joint_states", JointState, queue_size=10)
        self.st_pub = rospy.Publisher("/robot/state", RobotAssemblyState, queue_size=10)
        rospy.Subscriber("/robot/set_super_enable", Bool, self.on_enable)
        rospy.Subscriber("/robot/set_super_stop", Empty, self.on_stop)
        rospy.Subscriber("/robot/limb/right/joint_command", JointCommand, self.on_command)
        rospy.Subscriber("/fake/estop", Empty, self.on_estop)
        self.server = actionlib.SimpleActionServer(
            "/robot/limb/right/follow_joint_trajectory", FollowJointTrajectoryAction, execute_cb=self.on_goal, auto_start=False
        )
        self.server.start()

    # --- callbacks -------------------------------------------------------
    def on_enable(self, msg):
        with self.lock:
            self.rec["enable_received"] += 1
            if msg.data and not self.estop:
                self.enabled = True
                self.stopped = False
            elif not msg.data:
                self.enabled = False

    def on_stop(self, _msg):
        with self.lock:
            self.rec["stop_received"] += 1
            self.enabled = False
            self.cmd = None
            self.traj = None

    def on_estop(self, _msg):
        with self.lock:
            self.estop = True
            self.stopped = True
            self.enabled = False
            self.cmd = None
            self.traj = None
            self.rec["estopped"] = True

    def note_velocity(self, j, v):
        r = abs(v) / VLIM[j]
        self.rec["max_velocity"][j] = max(self.rec["max_velocity"][j], abs(v))
        self.rec["max_velocity_ratio"] = max(self.rec["max_velocity_ratio"], r)
        if r > 1.0 + 1e-6:
            self.rec["velocity_violations"] += 1

    def on_command(self, msg):
        if msg.mode != 1 or len(msg.names) != len(msg.position):
            return
        try:
            pos = [msg.position[list(msg.names).index(n)] for n in NAMES]
        except ValueError:
            return
        stamp = msg.header.stamp.to_sec()
        with self.lock:
            self.rec["commands_received"] += 1
            if not self.enabled:
                return
            for j in range(7):
                if not (LOWER[j] <= pos[j] <= UPPER[j]):
                    self.rec["position_violations"] += 1
            if self.prev_cmd is None or stamp - self.prev_cmd[0] > 0.2:
                if max(abs(a - b) for a, b in zip(pos, self.q)) > 0.2:
                    self.rec["command_jumps"] += 1
                    self.rec["velocity_violations"] += 1
            elif stamp - self.prev_cmd[0] > 0.004:
                dt = stamp - self.prev_cmd[0]
                for j in range(7):
                    self.note_velocity(j, (pos[j] - self.prev_cmd[1][j]) / dt)
            self.prev_cmd = (stamp, pos)
            self.cmd = (time.monotonic(), pos)
            if self.marker_path:
                now = time.monotonic()
                if self.first_cmd is None:
                    self.first_cmd = now
                t = now - self.first_cmd
                c = self.rec["commanded"]
                if not c or t - c[-1]["t"] >= 0.02:
                    c.append({"t": t, "q": pos, "marker": self.marker_at(t)})

    def on_goal(self, goal):
        from control_msgs.msg import FollowJointTrajectoryResult

        res = FollowJointTrajectoryResult()
        tr = goal.trajectory
        with self.lock:
            self.rec["goals_received"] += 1
        if sorted(tr.joint_names) != sorted(NAMES) or not tr.points:
            res.error_code = -2
            res.error_string = "joint names %s do not match %s" % (list(tr.joint_names), NAMES)
            self.server.set_aborted(res, res.error_string)
            return
        idx = [list(tr.joint_names).index(n) for n in NAMES]
        pts = []
        for p in tr.points:
            pos = [p.positions[i] for i in idx]
            vel = [p.velocities[i] for i in idx] if len(p.velocities) == len(idx) else [0.0] * 7
            pts.append((p.time_from_start.to_sec(), pos, vel))
        with self.lock:
            first_gap = max(abs(a - b) for a, b in zip(pts[0][1], self.q))
            enabled = self.enabled
        if first_gap > 0.2 or not enabled:
            res.error_code = -1
            res.error_string = "first point %.3f rad from the current joints" % first_gap if enabled else "robot not enabled"
            self.server.set_aborted(res, res.error_string)
            with self.lock:
                self.rec["goals_aborted"] += 1
            return
        for (t0, p0, v0), (t1, p1, v1) in zip(pts, pts[1:]):
            h = t1 - t0
            for j in range(7):
                if not (LOWER[j] <= p1[j] <= UPPER[j]):
                    self.rec["position_violations"] += 1
                if h <= 0:
                    continue
                for k in range(11):
                    _, v = hermite(p0[j], p1[j], v0[j], v1[j], h, h * k / 10.0)
                    with self.lock:
                        self.note_velocity(j, v)
        with self.lock:
            self.traj = (time.monotonic(), pts)
        end = pts[-1][0]
        rate = self.rospy.Rate(100)
        while not self.rospy.is_shutdown():
            if self.server.is_preempt_requested():
                with self.lock:
                    self.traj = None
                self.server.set_preempted()
                return
            with self.lock:
                active = self.traj is not None
                start = self.traj[0] if active else 0.0
                err = max(abs(a - b) for a, b in zip(self.q, pts[-1][1]))
                estop = self.estop
            if not active:
                res.error_code = -4
                res.error_string = "stopped (e-stop)" if estop else "stopped"
                self.server.set_aborted(res, res.error_string)
                with self.lock:
                    self.rec["goals_aborted"] += 1
                return
            if time.monotonic() - start >= end and err < 1e-3:
                with self.lock:
                    self.traj = None
                    self.rec["goals_succeeded"] += 1
                res.error_code = 0
                self.server.set_succeeded(res)
                return
            if time.monotonic() - start > end + 1.0:
                with self.lock:
                    self.traj = None
                res.error_code = -5
                res.error_string = "goal tolerance violated (%.4f rad)" % err
                self.server.set_aborted(res, res.error_string)
                return
            rate.sleep()

    # --- main loop ---------------------------------------------------------
    def desired(self, now):
        if self.cmd is not None and now - self.cmd[0] < 0.2:
            return self.cmd[1]
        if self.traj is not None:
            start, pts = self.traj
            t = now - start
            if t >= pts[-1][0]:
                return pts[-1][1]
            for (t0, p0, v0), (t1, p1, v1) in zip(pts, pts[1:]):
                if t0 <= t < t1:
                    return [hermite(p0[j], p1[j], v0[j], v1[j], t1 - t0, t - t0)[0] for j in range(7)]
        return None

    def step(self, dt):
        now = time.monotonic()
        with self.lock:
            if self.enabled and not self.stopped:
                want = self.desired(now)
                if want is not None:
                    for j in range(7):
                        d = want[j] - self.q[j]
                        cap = VLIM[j] * dt
                        if abs(d) > cap * 1.05 + 1e-9:
                            # Physically clamped; can be scheduling jitter of this loop, so
                            # informational (violations are judged on the commands).
                            self.rec["tracking_clamps"] += 1
                        d = max(-cap, min(cap, d))
                        self.q[j] = max(LOWER[j], min(UPPER[j], self.q[j] + d))
            self.rec["final_joints"] = dict(zip(NAMES, self.q))
            q = list(self.q)
            st = self.RobotAssemblyState()
            st.homed = True
            st.ready = self.enabled
            st.enabled = self.enabled
            st.stopped = self.stopped
            st.error = False
            st.estop_button = 1 if self.estop else 0
            st.estop_source = 1 if self.estop else 0
        js = self.JointState()
        js.header.stamp = self.rospy.Time.now()
        js.name = ["head_pan"] + NAMES
        js.position = [self.head_pan] + q
        js.velocity = [0.0] * 8
        js.effort = [0.0] * 8
        self.js_pub.publish(js)
        self.st_pub.publish(st)

    def marker_at(self, t):
        x0, y0, z0, x1, y1, z1, dur, _r = self.marker_path
        u = min(max(t / dur, 0.0), 1.0)
        return [x0 + u * (x1 - x0), y0 + u * (y1 - y0), z0 + u * (z1 - z0)]

    def publish_marker(self):
        from visualization_msgs.msg import Marker, MarkerArray
        with self.lock:
            t = 0.0 if self.first_cmd is None else time.monotonic() - self.first_cmd
        c = self.marker_at(t)
        m = Marker()
        m.header.frame_id = "base"
        m.header.stamp = self.rospy.Time.now()
        m.ns = "fake"
        m.id = 1
        m.type = Marker.SPHERE
        m.action = Marker.ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = c
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 2.0 * self.marker_path[7]
        m.color.r, m.color.a = 1.0, 1.0
        self.marker_pub.publish(MarkerArray(markers=[m]))

    def write_record(self):
        if not self.record_path:
            return
        with self.lock:
            text = json.dumps(self.rec)
        tmp = self.record_path + ".tmp"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, self.record_path)

    def spin(self):
        rate = self.rospy.Rate(100)
        last = time.monotonic()
        last_write = 0.0
        while not self.rospy.is_shutdown():
            now = time.monotonic()
            if self.estop_file and not self.estop and os.path.exists(self.estop_file):
                self.on_estop(None)
            self.step(now - last)
            last = now
            if self.marker_pub is not None and int(now * 100) % 2 == 0:
                self.publish_marker()
            if now - last_write > 0.1:
                self.write_record()
                last_write = now
            try:
                rate.sleep()
            except self.rospy.ROSInterruptException:
                break
        self.write_record()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--msgs", required=True, help="clients/sawyer-bridge/msgs")
    ap.add_argument("--record", default="", help="JSON file for the record")
    ap.add_argument("--gen-dir", default="", help="where to generate the message modules (default: a temp dir)")
    ap.add_argument("--estop-file", default="", help="an e-stop is injected when this file appears")
    ap.add_argument("--markers-topic", default="", help="publish a moving obstacle marker on this topic")
    ap.add_argument("--marker-path", default="", help="x0,y0,z0,x1,y1,z1,T,R: a sphere of radius R moving from p0 to p1 over T s")
    args, _ = ap.parse_known_args()
    if args.gen_dir:
        out = args.gen_dir
        os.makedirs(out, exist_ok=True)
    else:
        out = tempfile.mkdtemp(prefix="fake_sawyer_msgs_")
        import atexit, shutil
        atexit.register(shutil.rmtree, out, True)
    generate_messages(args.msgs, out)
    node = FakeSawyer(args)
    print("fake_sawyer: ready", flush=True)
    node.spin()


if __name__ == "__main__":
    main()
