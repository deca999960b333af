"""Recorded samples that did not come over DDS (e.g. the LSTM's training data) as a rosbag2 bag.

The ROS side of writing them: CDR serialisation with rclpy, so the data cores stay ROS-free.
"""
from __future__ import annotations

from pathlib import Path


def write_episodes(folder, thetas, pressures, dt: float, topic: str = "/lstm_data/state") -> Path:
    """One JointState per theta_t (position theta_t [rad], effort u_t [Pa], the pressure applied
    from t to t+1; no effort on an episode's last sample), stamps at dt, episodes one second apart,
    each starting from rest."""
    from rclpy.serialization import serialize_message

    from . import ros_interface as ri
    from .bag import BagWriter

    folder = Path(folder)
    dt_ns, t = int(round(dt * 1e9)), 0
    with BagWriter(folder, compression="zstd") as w:
        w.add_topic(topic, "sensor_msgs/msg/JointState")
        for theta, u in zip(thetas, pressures):
            for k, angle in enumerate(theta):
                msg = ri.state_msg(t, float(angle), 0.0, float(u[k]) if k < len(u) else 0.0)
                if k == len(u):
                    msg.effort = []
                w.write(topic, serialize_message(msg), t, t)
                t += dt_ns
            t += 10**9
    return folder
