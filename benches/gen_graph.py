#!/usr/bin/env python3
"""Write an OctoMap scan graph (.graph) of N nodes, two points each, for timing the reader:

    python3 benches/gen_graph.py 30000 g30k.graph && /usr/bin/time -f "%e s %M KB" rmap stats g30k.graph
"""
import struct
import sys

n = int(sys.argv[1])
with open(sys.argv[2], "wb") as out:
    out.write(struct.pack("<I", n))
    for i in range(n):
        out.write(struct.pack("<I", 2))  # points in this node's scan
        for k in range(2):
            out.write(struct.pack("<i3d", 3, float(k), 0.5, -float(i)))
        # pose: a 3-vector, then a 4-quaternion (w x y z)
        out.write(struct.pack("<i3di4d", 3, float(i), 0.0, 0.0, 4, 1.0, 0.0, 0.0, 0.0))
        out.write(struct.pack("<I", i))  # node id
    out.write(struct.pack("<I", 0))  # edges
