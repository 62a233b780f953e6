#!/usr/bin/env python3
"""Write the seed corpus of the fuzz harnesses from the golden vectors.

Usage: make_corpus.py GOLDEN_VECTORS OUT_DIR

Creates OUT_DIR/<harness>/ for every harness and fills it with inputs
built from core/tests/golden_vectors.txt: the single-frame harnesses get
each vector's bytes; the streaming harnesses get concatenations of the
vectors behind a chunk plan (see fuzz/fuzz_common.h: a control byte,
chunk size bytes, then the stream). The corpus is build output, not
committed.
"""
import hashlib
import os
import sys


def read_vectors(path):
    vectors = []
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            line = line.split("#", 1)[0].split()
            if len(line) < 2:
                continue
            kind, hex_bytes = line[0], line[1]
            data = b"" if hex_bytes == "-" else bytes.fromhex(hex_bytes)
            fields = dict(item.split("=", 1) for item in line[2:] if "=" in item)
            vectors.append((kind, data, fields))
    return vectors


# Chunk plans: whole stream at once, byte by byte, and mixed sizes
# including zero-length calls (fuzz_common.h).
PLANS = [bytes([0x00, 0xFF]), bytes([0x00, 0x01]), bytes([0x03, 0x07, 0x00, 0x0D, 0x02])]


def plans(stream, control_bits=0):
    for plan in PLANS:
        yield bytes([plan[0] | control_bits]) + plan[1:] + stream


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    vectors = read_vectors(sys.argv[1])
    out = sys.argv[2]

    def of(*kinds, **where):
        return [data for kind, data, fields in vectors
                if kind in kinds and all(fields.get(k) == v for k, v in where.items())]

    corpus = {name: [] for name in (
        "onbody", "sync", "bridge_frame", "bridge_stream", "offbody_v1", "offbody_v2",
        "offbody_stream", "rawlog_header", "rawlog_record", "rawlog_stream")}
    corpus["onbody"] = of("onbody_v1_full", "onbody_v1_half", "onbody_v2", "onbody_v3", "onbody_reject")
    corpus["sync"] = of("sync", "sync_reject")
    corpus["bridge_frame"] = of("bridge_frame", "bridge_reject")
    corpus["offbody_v1"] = of("offbody_v1") + of("offbody_reject", version="1")
    corpus["offbody_v2"] = of("offbody_v2") + of("offbody_reject", version="2")
    corpus["rawlog_header"] = of("rawlog_header", "rawlog_header_reject")
    corpus["rawlog_record"] = of("rawlog_record", "rawlog_record_reject")

    bridge_streams = [b"".join(of("bridge_frame"))] + of("bridge_stream") + of("bridge_reject")
    for stream in bridge_streams:
        corpus["bridge_stream"].extend(plans(stream))
    for version, bit in (("1", 0), ("2", 8)):
        streams = [b"".join(of("offbody_v%s" % version))] + of("offbody_stream", version=version)
        for stream in streams:
            corpus["offbody_stream"].extend(plans(stream, bit))
    # Whole logs start with the 24-byte header; the stream decoder reads what follows.
    rawlog_streams = [b"".join(of("rawlog_record"))] + [log[24:] for log in of("rawlog_stream")]
    for stream in rawlog_streams:
        corpus["rawlog_stream"].extend(plans(stream))

    total = 0
    for name, inputs in corpus.items():
        directory = os.path.join(out, name)
        os.makedirs(directory, exist_ok=True)
        for data in inputs:
            digest = hashlib.sha1(data).hexdigest()
            with open(os.path.join(directory, "seed-" + digest), "wb") as handle:
                handle.write(data)
        if not inputs:
            sys.exit("no golden vectors for harness %s" % name)
        total += len(inputs)
    print("seed corpus: %d inputs for %d harnesses in %s" % (total, len(corpus), out))


if __name__ == "__main__":
    main()
