#!/usr/bin/env python3
"""Decode frames emitted by hugdrl's Rust codec with cantools and the DBC.

Usage: check_dbc.py DBC FRAMES.jsonl

Each line of FRAMES.jsonl is {"id": int, "data": "hex", "expect": {signal: value}}
written by tests/tests/dbc_cantools.rs. Every expected signal must decode to
the same physical value (within 1e-4 + 1e-6·|value|: the Rust side holds
physical values as f32, whose relative rounding is 6e-8)
and the DBC must not decode signals the Rust side did not state. Exits 1 on
any mismatch, naming the line, message and signal.
"""
import json
import sys

import cantools


def main() -> int:
    dbc, frames = sys.argv[1], sys.argv[2]
    db = cantools.database.load_file(dbc)
    failures = 0
    checked = 0
    with open(frames, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            rec = json.loads(line)
            msg = db.get_message_by_frame_id(rec["id"])
            data = bytes.fromhex(rec["data"])
            got = msg.decode(data, decode_choices=False, scaling=True)
            want = rec["expect"]
            if set(got) != set(want):
                print(f"{frames}:{lineno}: {msg.name}: DBC signals {sorted(set(got) ^ set(want))} differ")
                failures += 1
                continue
            for name, value in want.items():
                checked += 1
                if abs(float(got[name]) - float(value)) > 1e-4 + 1e-6 * abs(float(value)):
                    print(f"{frames}:{lineno}: {msg.name}.{name}: cantools {got[name]} != rust {value}")
                    failures += 1
    print(f"cantools {cantools.__version__}: {checked} signal values checked, {failures} mismatches")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
