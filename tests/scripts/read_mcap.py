#!/usr/bin/env python3
"""Independent check of an MCAP file written by selectfusion: decodes it with the `mcap` and
`mcap-ros2-support` packages (not with our code) and prints a JSON summary per topic."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path):
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros in reader.iter_decoded_messages():
            t = out.setdefault(channel.topic, {"schema": schema.name, "count": 0})
            t["count"] += 1
            if t["count"] > 1:
                continue
            stamp = None
            if hasattr(ros, "header"):
                stamp = ros.header.stamp.sec * 1_000_000_000 + ros.header.stamp.nanosec
            t["first_stamp_ns"] = stamp
            if schema.name.endswith("Imu"):
                t["first"] = [ros.angular_velocity.x, ros.angular_velocity.y, ros.angular_velocity.z,
                              ros.linear_acceleration.x, ros.linear_acceleration.y, ros.linear_acceleration.z]
            elif schema.name.endswith("PoseStamped"):
                p, q = ros.pose.position, ros.pose.orientation
                t["first"] = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
            elif schema.name.endswith("/Image"):
                t["first"] = {"width": ros.width, "height": ros.height, "encoding": ros.encoding,
                              "step": ros.step, "sum": int(sum(bytes(ros.data)))}
            elif schema.name.endswith("PointCloud2"):
                t["first"] = {"points": ros.width * ros.height, "fields": [fl.name for fl in ros.fields]}
            elif schema.name.endswith("CameraInfo"):
                t["first"] = list(ros.k)
            elif schema.name.endswith("TFMessage"):
                t["first"] = [[tr.header.frame_id, tr.child_frame_id, tr.transform.translation.x,
                               tr.transform.translation.z] for tr in ros.transforms]
    print(json.dumps(out, sort_keys=True))


if __name__ == "__main__":
    main(sys.argv[1])
