"""Writing the older RealSense ``.bag`` (ROS1) format, as RealSense Viewer and SDK 2.x < 2.55 wrote it.

pyrealsense2 2.59 writes only .db3, but users hold .bag files; this writes one with the pure-Python
``rosbags`` package so the SDK's ROS1 reader is tested for real. Topics and message types follow
librealsense's ROS1 file layout (file version 2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from smartpack.geometry import DepthFrame

_STREAM_INFO = "uint32 fps\nstring encoding\nbool is_recommended\n"  # realsense_msgs/StreamInfo


def write_ros1_bag(path: str | Path, frames: list[DepthFrame]) -> Path:
    """A RealSense ROS1 .bag of ``frames`` (one depth stream, all from one camera)."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(_STREAM_INFO, "realsense_msgs/msg/StreamInfo"))
    T = ts.types
    f0 = frames[0]
    K = f0.intrinsics
    path = Path(path)
    with Writer(path) as w:

        def write(conn, t_ns: int, msg) -> None:
            w.write(conn, t_ns, ts.serialize_ros1(msg, msg.__msgtype__))

        def static(topic: str, *msgs) -> None:
            conn = w.add_connection(topic, msgs[0].__msgtype__, typestore=ts, latching=1)
            for msg in msgs:
                write(conn, 1, msg)  # ROS time 0 is invalid

        def kv(d: dict) -> list:
            return [T["diagnostic_msgs/msg/KeyValue"](key=k, value=str(v)) for k, v in d.items()]

        header = T["std_msgs/msg/Header"]
        stamp = T["builtin_interfaces/msg/Time"]
        static("/file_version", T["std_msgs/msg/UInt32"](data=2))
        static("/device_0/info", *kv({"Name": "Intel RealSense D435", "Serial Number": f0.serial}))
        static("/device_0/sensor_0/info", *kv({"Name": "Stereo Module"}))
        static("/device_0/sensor_0/property", *kv({"Depth Units": f"{f0.depth_scale_m:.6f}"}))
        static("/device_0/sensor_0/Depth_0/info",
               T["realsense_msgs/msg/StreamInfo"](fps=30, encoding="mono16", is_recommended=True))
        static("/device_0/sensor_0/Depth_0/info/camera_info", T["sensor_msgs/msg/CameraInfo"](
            header=header(seq=0, stamp=stamp(sec=0, nanosec=0), frame_id="0"), height=K.height, width=K.width,
            distortion_model="Brown Conrady", D=np.zeros(5), K=K.K.ravel(), R=np.zeros(9), P=np.zeros(12),
            binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        ))
        static("/device_0/sensor_0/Depth_0/tf/0", T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ))
        image = w.add_connection("/device_0/sensor_0/Depth_0/image/data", "sensor_msgs/msg/Image", typestore=ts)
        meta = w.add_connection("/device_0/sensor_0/Depth_0/image/metadata", "diagnostic_msgs/msg/KeyValue",
                                typestore=ts)
        for i, f in enumerate(frames):
            t_ns = int(round(f.timestamp_s * 1e9)) or i + 2
            sec, nsec = divmod(t_ns, 1_000_000_000)
            write(image, t_ns, T["sensor_msgs/msg/Image"](
                header=header(seq=i, stamp=stamp(sec=sec, nanosec=nsec), frame_id="0"), height=K.height,
                width=K.width, encoding="mono16", is_bigendian=0, step=2 * K.width,
                data=np.ascontiguousarray(f.depth_raw).view(np.uint8).ravel(),
            ))
            for msg in kv({"Frame Counter": f.frame_number, "timestamp_domain": "Hardware Clock"}):
                write(meta, t_ns, msg)
    return path
