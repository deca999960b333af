"""What the bag tests share: sample messages of every topic, a recorded bag, and two independent readers.

CDR bytes come from the ``rosbags`` typestore (rclpy's serialize_message may pad with garbage on
Jazzy/Fast DDS); bags are read back with ``rosbags.rosbag2.Reader`` + ``deserialize_cdr`` (strict
about sizes) and with ``mcap`` + ``mcap_ros2``'s decoder, which decodes with our schema text.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from finger_common import bag
from finger_common.bag import BagWriter

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TYPES = {
    '/finger/state': 'sensor_msgs/msg/JointState',
    '/finger/pressure_cmd': 'sensor_msgs/msg/FluidPressure',
    '/finger/reference': 'trajectory_msgs/msg/JointTrajectory',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/finger/mesh': 'visualization_msgs/msg/Marker',
    '/clock': 'rosgraph_msgs/msg/Clock',
}



def _time(ns: int):
    return T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, frame: str = 'finger_base'):
    return T['std_msgs/msg/Header'](stamp=_time(ns), frame_id=frame)


def sample_msg(type_name: str, i: int, ns: int):
    f = np.float64
    if type_name == 'sensor_msgs/msg/JointState':
        return T[type_name](header=_header(ns), name=['tip_angle'],
                            position=np.array([0.01 * i], dtype=f),
                            velocity=np.array([-0.5 + i], dtype=f),
                            effort=np.array([], dtype=f))
    if type_name == 'sensor_msgs/msg/FluidPressure':
        return T[type_name](header=_header(ns), fluid_pressure=1000.0 * i + 0.25, variance=0.0)
    if type_name == 'trajectory_msgs/msg/JointTrajectory':
        point = T['trajectory_msgs/msg/JointTrajectoryPoint']
        dur = T['builtin_interfaces/msg/Duration']
        return T[type_name](header=_header(ns), joint_names=['tip_angle'], points=[
            point(positions=np.array([0.1 * i + k * 0.05], dtype=f),
                  velocities=np.array([], dtype=f), accelerations=np.array([], dtype=f),
                  effort=np.array([], dtype=f),
                  time_from_start=dur(sec=0, nanosec=50_000_000 * k)) for k in range(3)])
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        status = T['diagnostic_msgs/msg/DiagnosticStatus']
        kv = T['diagnostic_msgs/msg/KeyValue']
        return T[type_name](header=_header(ns), status=[status(
            level=i % 3, name='finger_sim: solver',
            message=f'ok step {i}', hardware_id='sim',
            values=[kv(key='real_time_factor', value=f'{1.5 + i:.3f}'),
                    kv(key='iterations', value=str(i))])])
    if type_name == 'visualization_msgs/msg/Marker':
        g = 'geometry_msgs/msg/'
        rgba = T['std_msgs/msg/ColorRGBA']
        return T[type_name](
            header=_header(ns), ns='finger', id=i, type=11, action=0,
            pose=T[g + 'Pose'](position=T[g + 'Point'](x=0.0, y=0.1 * i, z=0.0),
                               orientation=T[g + 'Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
            scale=T[g + 'Vector3'](x=1.0, y=1.0, z=1.0),
            color=rgba(r=0.25, g=0.5, b=0.625, a=1.0),  # exact in float32
            lifetime=T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0),
            frame_locked=True,
            points=[T[g + 'Point'](x=0.001 * k, y=0.002 * k + i, z=0.0) for k in range(6)],
            colors=[rgba(r=1.0, g=0.0, b=0.0, a=0.5)],
            texture_resource='',
            texture=T['sensor_msgs/msg/CompressedImage'](
                header=_header(ns), format='', data=np.array([1, 2, 3], dtype=np.uint8)),
            uv_coordinates=[T['visualization_msgs/msg/UVCoordinate'](u=0.5, v=0.25)],
            text='', mesh_resource='',
            mesh_file=T['visualization_msgs/msg/MeshFile'](
                filename='', data=np.array([], dtype=np.uint8)),
            mesh_use_embedded_materials=False)
    if type_name == 'rosgraph_msgs/msg/Clock':
        return T[type_name](clock=_time(ns))
    raise AssertionError(type_name)


def plain(obj):
    """rosbags objects and mcap_ros2 decoded objects -> comparable Python values."""
    if isinstance(obj, np.ndarray):
        return [plain(x) for x in obj.tolist()]
    if isinstance(obj, (bytes, bytearray)):
        return list(obj)
    if isinstance(obj, (list, tuple)):
        return [plain(x) for x in obj]
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if dataclasses.is_dataclass(obj):  # rosbags: the message's fields, not its constants
        return {name: plain(getattr(obj, name)) for name, _ in TS.fielddefs[obj.__msgtype__][1]}
    if hasattr(obj, '__slots__') and not isinstance(obj, (str, int, float, bool)):
        return {k: plain(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, float):
        return float(obj)
    return obj


def record_bag(path: Path, *, n: int = 4, compression=None, chunk_size=1024 * 1024,
            t0: int = 1_700_000_000_000_000_000, close: bool = True, **kw):
    """Write ``n`` messages per topic; return the writer and [(topic, log, pub, bytes, msg)]."""
    written = []
    w = BagWriter(path, compression=compression, chunk_size=chunk_size, **kw)
    for topic, type_name in TYPES.items():
        w.add_topic(topic, type_name, qos_profiles=[bag.qos_dict(
            durability='transient_local' if topic == '/clock' else 'volatile')])
    for i in range(n):
        for k, (topic, type_name) in enumerate(TYPES.items()):
            log = t0 + i * 50_000_000 + k * 1000
            msg = sample_msg(type_name, i, log - 500)
            data = bytes(TS.serialize_cdr(msg, type_name))
            w.write(topic, data, log, log - 500)
            written.append((topic, log, log - 500, data, msg))
    if close:
        w.close()
    return w, written


def read_rosbags(path: Path):
    with Reader(path) as reader:
        out = []
        for conn, timestamp, raw in reader.messages():
            out.append((conn.topic, timestamp, bytes(raw), TS.deserialize_cdr(raw, conn.msgtype)))
        return out, reader


def read_mcap(mcap_path: Path):
    with open(mcap_path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = [(ch.topic, m.log_time, m.publish_time, bytes(m.data), dec)
               for _, ch, m, dec in reader.iter_decoded_messages()]
        return out


def check_messages(path: Path, written, mcap_name: str | None = None):
    got, _ = read_rosbags(path)
    assert len(got) == len(written)
    for (topic, log, _, data, msg), (g_topic, g_time, g_raw, g_msg) in zip(written, got):
        assert (g_topic, g_time, g_raw) == (topic, log, data)
        assert plain(g_msg) == plain(msg)
    mcap_path = path / (mcap_name or f'{path.name}_0.mcap')
    got = read_mcap(mcap_path)
    assert len(got) == len(written)
    for (topic, log, pub, data, msg), (g_topic, g_log, g_pub, g_raw, g_dec) in zip(written, got):
        assert (g_topic, g_log, g_pub, g_raw) == (topic, log, pub, data)
        assert plain(g_dec) == plain(msg)


def with_timeouts(source: Path, out: Path, count: int) -> Path:
    """``source`` rewritten with every simulator diagnostics reporting ``count`` lockstep timeouts
    (the steps it gave up waiting for a command), as a run on a loaded machine records them."""
    reader = bag.BagReader(source)
    diagnostics = 'diagnostic_msgs/msg/DiagnosticArray'
    with BagWriter(out) as writer:
        for topic, type_name in reader.topics().items():
            writer.add_topic(topic, type_name)
        for m in reader.messages():
            data = m.data
            if reader.topics()[m.topic] == diagnostics:
                msg = TS.deserialize_cdr(data, diagnostics)
                status = [dataclasses.replace(s, values=[dataclasses.replace(kv, value=str(count))
                                                         if kv.key == 'timeouts' else kv for kv in s.values])
                          for s in msg.status]
                data = bytes(TS.serialize_cdr(dataclasses.replace(msg, status=status), diagnostics))
            writer.write(m.topic, data, m.log_time_ns, m.publish_time_ns)
    return out
