#!/usr/bin/env python3
"""The Python side of `cargo bench -p phantom_bag --bench bag_vs_python`.

argv[1]: payload file written by the bench (JSON header line, then per message: u8 topic
index, u64 log_time, u64 publish_time, u32 length, bytes). argv[2]: bag to write with the Python
mcap writer (same zstd chunking: 768 KiB chunks). argv[3]: Phantom's bag of the same data, to
read. argv[4]: Phantom's uncompressed bag of the same data. Prints one JSON line of
seconds: write, read_own, read_phantom, and the same without compression.
"""
import json
import struct
import sys
import time

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


def load(path):
    with open(path, 'rb') as f:
        header = json.loads(f.readline())
        data = f.read()
    msgs, at, head = [], 0, struct.Struct('<BQQI')
    while at < len(data):
        t, log, pub, n = head.unpack_from(data, at)
        at += head.size
        msgs.append((t, log, pub, data[at:at + n]))
        at += n
    return header, msgs


def write(path, header, msgs, compression=CompressionType.ZSTD):
    with open(path, 'wb') as f:
        w = Writer(f, chunk_size=header['chunk_size'], compression=compression)
        w.start(profile='ros2', library='python-mcap')
        ids = []
        for t in header['topics']:
            s = w.register_schema(name=t['type'], encoding='ros2msg', data=t['definition'].encode())
            ids.append(w.register_channel(topic=t['name'], message_encoding='cdr', schema_id=s,
                                          metadata={'offered_qos_profiles': t['qos'],
                                                    'topic_type_hash': t['hash']}))
        for seq, (t, log, pub, data) in enumerate(msgs):
            w.add_message(channel_id=ids[t], log_time=log, publish_time=pub, data=data, sequence=seq)
        w.finish()


def read(path):
    n = total = 0
    with open(path, 'rb') as f:
        for _schema, _channel, message in make_reader(f).iter_messages(log_time_order=True):
            n += 1
            total += len(message.data)
    return n, total


def main():
    header, msgs = load(sys.argv[1])
    t0 = time.perf_counter()
    write(sys.argv[2], header, msgs)
    t1 = time.perf_counter()
    own = read(sys.argv[2])
    t2 = time.perf_counter()
    ours = read(sys.argv[3])
    t3 = time.perf_counter()
    assert own == ours == (len(msgs), sum(len(m[3]) for m in msgs)), (own, ours)
    # Uncompressed: what the format handling itself costs, without zstd's share.
    write(sys.argv[2] + '.uncompressed', header, msgs, CompressionType.NONE)
    t4 = time.perf_counter()
    read(sys.argv[2] + '.uncompressed')
    t5 = time.perf_counter()
    ours_raw = read(sys.argv[4])
    t6 = time.perf_counter()
    assert ours_raw == ours
    print(json.dumps({'write': t1 - t0, 'read_own': t2 - t1, 'read_phantom': t3 - t2,
                      'write_uncompressed': t4 - t3, 'read_own_uncompressed': t5 - t4,
                      'read_phantom_uncompressed': t6 - t5, 'messages': len(msgs)}))


if __name__ == '__main__':
    main()
