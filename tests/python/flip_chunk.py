"""Flips one bit in the middle of N chunks of an MCAP file (found through its
chunk index, spread evenly: N=1 the middle one; `first` the first chunk alone;
`all` every chunk), for the tests of damaged recordings. Prints one JSON line: the number of chunks and, per flipped chunk in
file order, its byte range and its messages' log times (ns).

    python3 flip_chunk.py run.mcap [N|first|all]
"""
import json
import sys

from mcap.reader import make_reader


def main(path, n):
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    if n == "first":
        picked = chunks[:1]
    elif n == "all":
        picked = chunks
    else:
        n = int(n)
        picked = [chunks[len(chunks) * (i + 1) // (n + 1)] for i in range(n)]
    data = bytearray(open(path, "rb").read())
    for chunk in picked:
        data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x10
    open(path, "wb").write(data)
    print(json.dumps({
        "chunks": len(chunks),
        "flipped": [{
            "start": c.chunk_start_offset,
            "end": c.chunk_start_offset + c.chunk_length,
            "first_ns": c.message_start_time,
            "last_ns": c.message_end_time,
        } for c in picked],
    }))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "1")
