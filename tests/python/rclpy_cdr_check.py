#!/usr/bin/env python3
"""Checks Phantom's CDR against rclpy's serializer (and rosbags' for the Livox types).

Input (argv[1]): JSON list of {"type", "cdr_hex", "value"} written by msgs/tests/rclpy_interop.rs;
a type is a message (`pkg/msg/Name`) or one half of a service (`pkg/srv/Name_Request`).
For each sample:
  1. builds the message from "value" with the rclpy message class and serializes it with
     rclpy.serialization.serialize_message: Phantom's bytes must equal these, except that rclpy
     pads a fixed-size message to a multiple of 4 with uninitialised bytes;
  2. deserializes Phantom's bytes with rclpy and compares every field with "value".
Output (argv[2]): JSON list of {"type", "peer", "peer_hex", "failures": [...]}; the Rust side
decodes "peer_hex" with Phantom and checks it re-encodes to its own bytes.
JSON null stands for NaN (the only non-finite value the samples use).
"""
import array
import importlib
import json
import math
import pathlib
import re
import sys

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

REPO = pathlib.Path(__file__).resolve().parents[2]
SEQ = re.compile(r'^sequence<([^,>]+)(?:, ?\d+)?>$')
FIXED = re.compile(r'^(.+)\[(\d+)\]$')
FLOATS = {'float', 'double'}
SIZES = {'boolean': 1, 'octet': 1, 'char': 1, 'byte': 1, 'int8': 1, 'uint8': 1, 'int16': 2,
         'uint16': 2, 'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8, 'double': 8}
INTS = {'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64', 'octet', 'char', 'byte'}


# rosidl gives a structure with no fields this one member; rclpy's class hides it.
EMPTY_MEMBER = 'structure_needs_at_least_one_member'


def msg_class(type_name):
    parts = type_name.split('/')  # pkg/msg/Name, pkg/srv/Name_Request or, in field types, pkg/Name
    pkg, name = parts[0], parts[-1]
    kind = 'srv' if len(parts) == 3 and parts[1] == 'srv' else 'msg'
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def scalar(base, v):
    if base in FLOATS:
        return math.nan if v is None else float(v)
    if base == 'boolean':
        return bool(v)
    if base == 'octet':  # a `byte`: rclpy holds it as a 1-byte bytes, the JSON as a number
        return bytes([int(v)])
    if base in INTS:
        return int(v)
    if base in ('string', 'wstring'):
        return str(v)
    return build(msg_class(base), v)


def convert(typ, v):
    m = SEQ.match(typ)
    if m:
        base = m.group(1)
        if base in ('uint8', 'octet'):
            return bytes(v)
        return [scalar(base, x) for x in v]
    m = FIXED.match(typ)
    if m:
        return [scalar(m.group(1), x) for x in v]
    return scalar(typ, v)


def build(cls, value):
    msg = cls()
    for name, typ in cls.get_fields_and_field_types().items():
        setattr(msg, name, convert(typ, value[name]))
    return msg


def plain(v, typ=None):
    if typ == 'octet':  # a scalar `byte` field, a 1-byte bytes in rclpy
        return v[0]
    if hasattr(v, 'get_fields_and_field_types'):
        return {k: plain(getattr(v, k), t) for k, t in v.get_fields_and_field_types().items()}
    if hasattr(v, '__dataclass_fields__'):  # a rosbags message
        return {k: plain(getattr(v, k)) for k in v.__dataclass_fields__ if k != '__msgtype__'}
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple, array.array, np.ndarray)):
        return [plain(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


def same(a, b, path, failures):
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            failures.append(f'{path}: fields {sorted(a)} != {sorted(b)}')
        for k in a.keys() & b.keys():
            same(a[k], b[k], f'{path}.{k}', failures)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            failures.append(f'{path}: length {len(a)} != {len(b)}')
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f'{path}[{i}]', failures)
    elif isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or a is None or b is None:
        if a != b:
            failures.append(f'{path}: {a!r} != {b!r}')
    elif a != b and np.float32(a) != np.float32(b):
        # Phantom's JSON prints a float32 in its shortest float32 form; rclpy widens it to double.
        failures.append(f'{path}: {a!r} != {b!r}')


def livox_typestore():
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ('CustomPoint', 'CustomMsg'):
        text = (REPO / 'msgs/interfaces/livox_ros_driver2/msg' / f'{name}.msg').read_text()
        types.update(get_types_from_msg(text, f'livox_ros_driver2/msg/{name}'))
    store.register(types)
    return store


def livox_build(store, type_name, v):
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    Point = store.types['livox_ros_driver2/msg/CustomPoint']

    def point(p):
        return Point(offset_time=p['offset_time'], x=math.nan if p['x'] is None else p['x'],
                     y=math.nan if p['y'] is None else p['y'], z=math.nan if p['z'] is None else p['z'],
                     reflectivity=p['reflectivity'], tag=p['tag'], line=p['line'])
    if type_name.endswith('CustomPoint'):
        return point(v)
    h = v['header']
    return store.types[type_name](
        header=Header(stamp=Time(sec=h['stamp']['sec'], nanosec=h['stamp']['nanosec']), frame_id=h['frame_id']),
        timebase=v['timebase'], point_num=v['point_num'], lidar_id=v['lidar_id'],
        rsvd=np.array(v['rsvd'], dtype=np.uint8), points=[point(p) for p in v['points']])


def padding(msg):
    """Offsets (from the start of the payload) of the CDR alignment padding in `msg`.

    Fast CDR leaves these bytes uninitialised, so they are the only ones that may differ; this
    walks the message with rclpy's own field types and the XCDR1 rule (a primitive aligns to its
    size, lengths to 4, alignment counted from the end of the 4-byte encapsulation header).
    """
    pads = set()

    def align(off, n):
        pad = (-off) % n
        pads.update(range(4 + off, 4 + off + pad))
        return off + pad

    def one(base, v, off):
        if base in SIZES:
            return align(off, SIZES[base]) + SIZES[base]
        if base in ('string', 'wstring'):
            return align(off, 4) + 4 + len(v.encode()) + 1
        return struct(v, off)

    def field(typ, v, off):
        m = SEQ.match(typ)
        if m:
            off = align(off, 4) + 4
            for x in v:
                off = one(m.group(1), x, off)
            return off
        m = FIXED.match(typ)
        if m:
            for x in v:
                off = one(m.group(1), x, off)
            return off
        return one(typ, v, off)

    def struct(v, off):
        fields = type(v).get_fields_and_field_types()
        if not fields:  # the one uint8 member rosidl adds
            return one('uint8', 0, off)
        for name, typ in fields.items():
            off = field(typ, getattr(v, name), off)
        return off

    return pads, 4 + struct(msg, 0)


def compare(ours, theirs, pads, end, peer, failures):
    if len(ours) != end:
        failures.append(f'phantom wrote {len(ours)} bytes, the layout has {end}')
    if not 0 <= len(theirs) - len(ours) < 4:
        failures.append(f'length: phantom {len(ours)} vs {peer} {len(theirs)}')
    for i, (a, b) in enumerate(zip(ours, theirs)):
        if i in pads:
            if a != 0:
                failures.append(f'padding byte {i} is {a:#04x}, not zero')
                return
        elif a != b:
            failures.append(f'byte {i}: phantom {a:#04x} vs {peer} {b:#04x}: {ours.hex()} vs {theirs.hex()}')
            return


def main():
    samples = json.loads(pathlib.Path(sys.argv[1]).read_text())
    store = None
    results = []
    for s in samples:
        ours = bytes.fromhex(s['cdr_hex'])
        failures = []
        if s['type'].startswith('livox_ros_driver2/'):
            store = store or livox_typestore()
            peer = 'rosbags'
            theirs = bytes(store.serialize_cdr(livox_build(store, s['type'], s['value']), s['type']))
            decoded = plain(store.deserialize_cdr(ours, s['type']))
            # rosbags zero-fills its padding: every byte must match.
            if ours != theirs:
                failures.append(f'bytes differ: phantom {ours.hex()} vs rosbags {theirs.hex()}')
        else:
            peer = 'rclpy'
            cls = msg_class(s['type'])
            msg = build(cls, s['value'])
            theirs = serialize_message(msg)
            decoded = plain(deserialize_message(ours, cls))
            compare(ours, theirs, *padding(msg), peer, failures)
            if not cls.get_fields_and_field_types():
                if s['value'] != {EMPTY_MEMBER: 0}:
                    failures.append(f'an empty structure written as {s["value"]}')
                s['value'] = {}
        same(decoded, s['value'], s['type'], failures)
        results.append({'type': s['type'], 'peer': peer, 'peer_hex': theirs.hex(), 'failures': failures})
    pathlib.Path(sys.argv[2]).write_text(json.dumps(results))


if __name__ == '__main__':
    main()
