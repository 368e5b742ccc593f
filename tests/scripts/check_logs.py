"""python-can's side of the ASC and BLF checks (tests/tests/python_can_logs.rs).

    check_logs.py read FILE.asc|FILE.blf OUT.log    python-can reads the log, writes candump lines
    check_logs.py write IN.log FILE.asc|FILE.blf    python-can writes the candump lines' frames

The format is the file's extension. Run with TZ=UTC: python-can reads and
writes ASC dates in local time.
"""
import re
import sys

import can

LINE = re.compile(r"\((\d+)\.(\d{6})\) can(\d+) ([0-9A-F]+)#(#?)([0-9A-FR]*) ([RT])$")


def candump(m: can.Message) -> str:
    us = round(m.timestamp * 1e6)
    stamp = f"({us // 10**6}.{us % 10**6:06d})"
    if m.is_error_frame:
        body = "20000000#"
    else:
        ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
        if m.is_fd:
            flags = 4 | (1 if m.bitrate_switch else 0) | (2 if m.error_state_indicator else 0)
            body = f"{ident}##{flags:X}{m.data.hex().upper()}"
        elif m.is_remote_frame:
            body = f"{ident}#R" + (str(m.dlc) if m.dlc else "")
        else:
            body = f"{ident}#{m.data.hex().upper()}"
    return f"{stamp} can{m.channel} {body} {'R' if m.is_rx else 'T'}"


def message(line: str) -> can.Message:
    g = LINE.match(line)
    if not g:
        raise ValueError(f"not a canonical candump line: {line!r}")
    secs, micros, channel, ident, fd, body, direction = g.groups()
    t = int(secs) + int(micros) / 1e6
    kw = dict(timestamp=t, channel=int(channel), is_rx=direction == "R")
    if ident == "20000000":
        return can.Message(is_error_frame=True, **kw)
    kw.update(arbitration_id=int(ident, 16), is_extended_id=len(ident) == 8)
    if fd:
        flags = int(body[0], 16)
        data = bytes.fromhex(body[1:])
        return can.Message(is_fd=True, bitrate_switch=bool(flags & 1), error_state_indicator=bool(flags & 2),
                           data=data, dlc=len(data), **kw)
    if body.startswith("R"):
        return can.Message(is_remote_frame=True, dlc=int(body[1:] or "0"), **kw)
    data = bytes.fromhex(body)
    return can.Message(data=data, dlc=len(data), **kw)


def main() -> None:
    mode, src, dst = sys.argv[1:4]
    if mode == "read":
        with open(dst, "w") as out:
            reader = can.ASCReader(src, relative_timestamp=False) if src.endswith(".asc") else can.BLFReader(src)
            for m in reader:
                out.write(candump(m) + "\n")
    elif mode == "write":
        writer = can.ASCWriter(dst) if dst.endswith(".asc") else can.BLFWriter(dst)
        with open(src) as f:
            for line in f:
                writer.on_message_received(message(line.rstrip("\n")))
        writer.stop()
    else:
        raise SystemExit(f"unknown mode {mode}")
    print(f"python-can {can.__version__}: {mode} done")


if __name__ == "__main__":
    main()
