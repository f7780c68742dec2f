"""An example ROS 2 node running a trained cutlab MPC on a robot (rclpy; not a cutlab dependency).

UNTESTED AGAINST ROS: cutlab's machines have no ROS 2. What is tested is the API it calls
(``cutlab.mpc.deploy.Deployment``, tests/deploy): fed a recorded rig trial's samples it gives the rig's
own commands. Check frames, signs and units on your arm before letting it move, with the knife in
free air first.

Subscribes:
    /ft_sensor/wrench  geometry_msgs/msg/WrenchStamped  tared F/T at the wrist, in the frame the
                       model learnt (the rig's world frame: X along the blade's normal, Z up), N
    /tool/pose         geometry_msgs/msg/PoseStamped    the knife edge centre in that frame, m
Publishes (at the model's rate, 100 Hz for the paper's model):
    /cutlab/cmd_vel          geometry_msgs/msg/TwistStamped    u = K_a (F_s - F_r) (+ u_x), m/s
    /cutlab/reference_force  geometry_msgs/msg/Vector3Stamped  F_r, N

Run:  python examples/ros2_mpc_node.py --home HOME --run RUN --object-top 0.04 --table-height 0.0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node

from cutlab.errors import InputError
from cutlab.model.runs import run_dir_of
from cutlab.mpc.controller import load_mpc
from cutlab.mpc.deploy import Deployment
from cutlab.paths import Home
from cutlab.rig.interface import TaskContext


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class CuttingMpc(Node):
    def __init__(self, deployment: Deployment, frame: str):
        super().__init__("cutlab_mpc")
        self.mpc, self.frame = deployment, frame
        self.create_subscription(WrenchStamped, "/ft_sensor/wrench", self.on_wrench, 10)
        self.create_subscription(PoseStamped, "/tool/pose", self.on_pose, 10)
        self.cmd = self.create_publisher(TwistStamped, "/cutlab/cmd_vel", 10)
        self.ref = self.create_publisher(Vector3Stamped, "/cutlab/reference_force", 10)
        self.create_timer(1.0 / deployment.rate_hz, self.tick)

    def on_wrench(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        self.mpc.wrench(_ns(msg.header.stamp), [f.x, f.y, f.z], [t.x, t.y, t.z])

    def on_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self.mpc.pose(_ns(msg.header.stamp), [p.x, p.y, p.z])

    def tick(self) -> None:
        now = self.get_clock().now()
        try:
            c = self.mpc.command(now.nanoseconds)
        except InputError as exc:  # no sample yet: command nothing
            self.get_logger().warn(str(exc), throttle_duration_sec=1.0)
            return
        twist = TwistStamped()
        twist.header.stamp, twist.header.frame_id = now.to_msg(), self.frame
        twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z = map(float, c.cmd_vel)
        self.cmd.publish(twist)
        ref = Vector3Stamped()
        ref.header = twist.header
        ref.vector.x, ref.vector.y, ref.vector.z = map(float, c.reference_force)
        self.ref.publish(ref)
        if c.planned:
            self.get_logger().info(f"plan F_r = {np.round(c.reference_force, 2).tolist()} N "
                                   f"in {1e3 * c.latency_s:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--home", required=True)
    ap.add_argument("--run", required=True)
    ap.add_argument("--table-height", type=float, required=True, help="m, z of the cutting board")
    ap.add_argument("--object-top", type=float, required=True, help="m, nominal z of the object's top")
    ap.add_argument("--saw-centre-y", type=float, default=0.0, help="m, Y of the object's centre")
    ap.add_argument("--frame", default="world")
    args = ap.parse_args()
    mpc = load_mpc(run_dir_of(Home(Path(args.home)), args.run) / "model")
    context = TaskContext(table_height=args.table_height, saw_centre_y=args.saw_centre_y,
                          object_top=args.object_top, control_dt=1.0 / mpc.predictor.rate_hz)
    deployment = Deployment(mpc, context)
    rclpy.init()
    node = CuttingMpc(deployment, args.frame)
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
