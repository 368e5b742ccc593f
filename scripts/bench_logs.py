"""python-can's readers timed on a log (`hugdrl bench logs` runs it).

    bench_logs.py candump|asc|blf FILE    prints: frames seconds
"""
import sys
import time

import can

kind, path = sys.argv[1], sys.argv[2]
reader = {"candump": can.CanutilsLogReader, "asc": can.ASCReader, "blf": can.BLFReader}[kind]
start = time.perf_counter()
n = sum(1 for _ in reader(path))
print(n, time.perf_counter() - start)
