#!/usr/bin/env python3
"""Reads a bag Phantom wrote with two independent readers and compares every message.

argv[1]: the .mcap bag. argv[2]: expected messages, JSON lines
{"topic", "log_time", "publish_time", "type", "msg"} in log-time order (msg: Phantom's JSON
with .msg field names, NaN as null). argv[3]: report JSON written here.

Readers:
  1. mcap + mcap-ros2-support: schema text taken from the bag, messages decoded in log order.
  2. rosbags AnyReader on the .mcap file, every type registered from the bag's schema text
     (the Livox types are not in rosbags' Jazzy store).
A float compares equal when identical, or, when the peer's value is exactly a float32 (a
float32 field), when both round to the same float32 (Phantom's JSON prints f32 shortest).
Also checks the rosbag2 conventions the readers do not enforce: profile, schema encoding,
channel metadata keys, the rosbag2 metadata record.
"""
import dataclasses
import json
import math
import pathlib
import sys

import numpy as np


def plain(v):
    """A decoded message (either reader) as JSON-like Python values."""
    if isinstance(v, (bytes, bytearray, memoryview)):
        return list(bytes(v))
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)) or type(v).__name__ == 'array':
        return [plain(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return None if math.isnan(f) else f
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (bool, int, str)) or v is None:
        return v
    slots = getattr(type(v), '__slots__', None)
    if slots:
        return {k: plain(getattr(v, k)) for k in slots}
    if dataclasses.is_dataclass(v):
        # Constants (upper case by ROS rule) are not fields; rosbags exposes them as such.
        return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)
                if f.name != '__msgtype__' and not f.name.isupper()}
    raise TypeError(f'cannot convert {type(v)}')


def same(exp, act, path, out):
    if isinstance(exp, dict):
        if not isinstance(act, dict):
            out.append(f'{path}: expected object, got {type(act).__name__}')
            return
        for k, v in exp.items():
            if k not in act:
                out.append(f'{path}.{k}: missing in peer')
            else:
                same(v, act[k], f'{path}.{k}', out)
        for k in act:
            if k not in exp and k != 'structure_needs_at_least_one_member':
                out.append(f'{path}.{k}: extra field in peer')
        return
    if isinstance(exp, list):
        if not isinstance(act, list) or len(exp) != len(act):
            out.append(f'{path}: expected {len(exp)} items, got {act!r:.80}')
            return
        for i, (a, b) in enumerate(zip(exp, act)):
            same(a, b, f'{path}[{i}]', out)
        return
    if exp is None or act is None:
        if exp is not act:
            out.append(f'{path}: {exp!r} != {act!r}')
        return
    if isinstance(exp, bool) or isinstance(act, bool):
        if bool(exp) != bool(act) or type(exp) is not type(act):
            out.append(f'{path}: {exp!r} != {act!r}')
        return
    if isinstance(exp, (int, float)) and isinstance(act, (int, float)):
        if exp == act:
            return
        if isinstance(act, float) and float(np.float32(act)) == act and np.float32(exp) == np.float32(act):
            return
        out.append(f'{path}: {exp!r} != {act!r}')
        return
    if exp != act:
        out.append(f'{path}: {exp!r} != {act!r}')


def check_mcap(bag, expected, failures):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != 'ros2':
            failures.append(f'mcap: profile {header.profile!r}')
        summary = reader.get_summary()
        for ch in summary.channels.values():
            sc = summary.schemas[ch.schema_id]
            if sc.encoding != 'ros2msg' or ch.message_encoding != 'cdr':
                failures.append(f'mcap: {ch.topic}: encodings {sc.encoding}/{ch.message_encoding}')
            for key in ('offered_qos_profiles', 'topic_type_hash'):
                if key not in ch.metadata:
                    failures.append(f'mcap: {ch.topic}: no {key} in channel metadata')
        meta = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        if len(meta) != 1 or 'serialized_metadata' not in meta[0].metadata:
            failures.append('mcap: no rosbag2 metadata record with serialized_metadata')
        elif meta[0].metadata.get('ROS_DISTRO') != 'jazzy':
            failures.append(f"mcap: ROS_DISTRO {meta[0].metadata.get('ROS_DISTRO')!r}")
        got = list(reader.iter_decoded_messages(log_time_order=True))
    if len(got) != len(expected):
        failures.append(f'mcap: {len(got)} messages, expected {len(expected)}')
    for i, ((schema, channel, message, decoded), exp) in enumerate(zip(got, expected)):
        where = f'mcap #{i} {channel.topic}'
        if (channel.topic, message.log_time, message.publish_time, schema.name) != (
                exp['topic'], exp['log_time'], exp['publish_time'], exp['type']):
            failures.append(f'{where}: header {channel.topic} {message.log_time} '
                            f'{message.publish_time} {schema.name} vs {exp}')
            continue
        same(exp['msg'], plain(decoded), where, failures)
    return len(got)


def check_rosbags(bag, expected, failures):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([pathlib.Path(bag)], default_typestore=store) as reader:
        types = {}
        for conn in reader.connections:
            types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        reader.typestore.register(types)
        got = list(reader.messages())
        n = 0
        if len(got) != len(expected):
            failures.append(f'rosbags: {len(got)} messages, expected {len(expected)}')
        for i, ((conn, t, raw), exp) in enumerate(zip(got, expected)):
            where = f'rosbags #{i} {conn.topic}'
            if (conn.topic, t, conn.msgtype) != (exp['topic'], exp['log_time'], exp['type']):
                failures.append(f'{where}: header {conn.topic} {t} {conn.msgtype} vs {exp}')
                continue
            same(exp['msg'], plain(reader.deserialize(raw, conn.msgtype)), where, failures)
            n += 1
    return len(got)


def main():
    bag, expected_path, out = sys.argv[1:4]
    expected = [json.loads(l) for l in pathlib.Path(expected_path).read_text().splitlines() if l]
    failures = []
    counts = {}
    for name, fn in (('mcap_ros2', check_mcap), ('rosbags', check_rosbags)):
        try:
            counts[name] = fn(bag, expected, failures)
        except Exception as e:  # report, do not crash: the Rust side prints it
            failures.append(f'{name}: {type(e).__name__}: {e}')
    pathlib.Path(out).write_text(json.dumps({'counts': counts, 'failures': failures[:200]}))


if __name__ == '__main__':
    main()
