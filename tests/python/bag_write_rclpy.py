#!/usr/bin/env python3
"""Writes a bag the way rosbag2 would, from rclpy-serialized messages, with the Python mcap writer.

argv[1]: JSON list of {"topic", "type", "definition", "type_hash", "log_time", "msg"} (msg: the
value with .msg field names, NaN as null). argv[2]: the .mcap to write. argv[3]: JSON list of
the rclpy CDR payloads as hex, in input order, written for the Rust side to compare.
Channel metadata and the schema follow rosbag2_storage_mcap: schema name = type, encoding
ros2msg, data = rosbag2's concatenated definition (given by the caller, who checks it is the
text rosbag2 writes), message encoding cdr, offered_qos_profiles + topic_type_hash.
"""
import importlib
import json
import math
import sys

from mcap.writer import CompressionType, Writer
from rclpy.serialization import serialize_message

QOS = ('- history: unknown\n  depth: 0\n  reliability: reliable\n  durability: volatile\n'
       '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n'
       '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n'
       '  liveliness: automatic\n'
       '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
       '  avoid_ros_namespace_conventions: false')


def msg_class(type_name):
    parts = type_name.split('/')
    return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[-1])


def build(cls, value):
    """An rclpy message of `cls` from a dict with .msg field names."""
    msg = cls()
    for name, typ in cls.get_fields_and_field_types().items():
        v = value[name]
        setattr(msg, name, convert(typ, v))
    return msg


def scalar(typ, v):
    if typ in ('float', 'double'):
        return math.nan if v is None else float(v)
    if typ == 'boolean':
        return bool(v)
    if typ == 'octet':  # a `byte`: rclpy holds it as a 1-byte bytes, the JSON as a number
        return bytes([int(v)])
    if typ in ('string', 'wstring') or typ.startswith('string<'):
        return v
    if '/' in typ:
        return build(msg_class(typ), v)
    return int(v)


def convert(typ, v):
    if typ.startswith('sequence<'):
        base = typ[len('sequence<'):].split(',')[0].rstrip('>')
        if base in ('uint8', 'octet'):
            return bytes(v)
        return [scalar(base, x) for x in v]
    if typ.endswith(']'):
        base = typ[:typ.index('[')]
        if base in ('uint8', 'octet'):
            return bytes(v)
        return [scalar(base, x) for x in v]
    return scalar(typ, v)


def main():
    items = json.load(open(sys.argv[1]))
    payloads = []
    with open(sys.argv[2], 'wb') as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile='ros2', library='python-mcap (rosbag2 conventions)')
        schemas, channels = {}, {}
        for it in items:
            if it['type'] not in schemas:
                schemas[it['type']] = w.register_schema(
                    name=it['type'], encoding='ros2msg', data=it['definition'].encode())
            if it['topic'] not in channels:
                channels[it['topic']] = w.register_channel(
                    topic=it['topic'], message_encoding='cdr', schema_id=schemas[it['type']],
                    metadata={'offered_qos_profiles': QOS, 'topic_type_hash': it['type_hash']})
            data = serialize_message(build(msg_class(it['type']), it['msg']))
            payloads.append(data.hex())
            w.add_message(channel_id=channels[it['topic']], log_time=it['log_time'],
                          publish_time=it['log_time'] - 1000, data=data)
        w.add_metadata('rosbag2', {'serialized_metadata': '', 'ROS_DISTRO': 'jazzy'})
        w.finish()
    json.dump(payloads, open(sys.argv[3], 'w'))


if __name__ == '__main__':
    main()
