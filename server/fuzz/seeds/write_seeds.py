#!/usr/bin/env python3
"""Writes a fuzzer's binary seed corpus from its text seeds (one JSON object a line).

  write_seeds.py NAME SEEDS.jsonl OUT_DIR

byte_ranges: {"name", "size", "range"} -> the representation's size as 8 bytes little-endian,
then the Range header (byte_ranges_fuzzer.cc reads its input that way).
"""
import json
import os
import struct
import sys


def main() -> int:
    name, seeds, out = sys.argv[1:4]
    os.makedirs(out, exist_ok=True)
    with open(seeds, encoding="utf-8") as lines:
        for line in lines:
            if not line.strip():
                continue
            seed = json.loads(line)
            if name == "byte_ranges":
                data = struct.pack("<q", seed["size"]) + seed["range"].encode("latin-1")
            else:
                print(f"write_seeds.py: no seed format for {name}", file=sys.stderr)
                return 1
            with open(os.path.join(out, seed["name"]), "wb") as f:
                f.write(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
