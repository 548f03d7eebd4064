"""Flips one bit in the middle of the middle chunk of an MCAP file (found through
its chunk index), for the tests of damaged recordings. Prints one JSON line: the
chunk's byte range and its messages' log times (ns).

    python3 flip_chunk.py run.mcap
"""
import json
import sys

from mcap.reader import make_reader


def main(path):
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    chunk = chunks[len(chunks) // 2]
    data = bytearray(open(path, "rb").read())
    at = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[at] ^= 0x10
    open(path, "wb").write(data)
    print(json.dumps({
        "chunks": len(chunks),
        "start": chunk.chunk_start_offset,
        "end": chunk.chunk_start_offset + chunk.chunk_length,
        "first_ns": chunk.message_start_time,
        "last_ns": chunk.message_end_time,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
