"""Write small seed TIFFs for fuzz_tiff (every layout tests/tiff_writer.py
knows) into the directory given.  /usr/bin/python3 fuzz/make_seeds.py DIR"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from tiff_writer import write_tiff  # noqa: E402

d = sys.argv[1]
os.makedirs(d, exist_ok=True)
z, y, x = np.mgrid[0:3, 0:9, 0:11].astype(float)
g8 = (20 + 200 * ((x - 5)**2 + (y - 4)**2 + (z - 1)**2 < 9)).astype(np.uint8)
g16 = g8.astype(np.uint16) * 257
write_tiff(os.path.join(d, "strips.tif"), g8, rows=4)
write_tiff(os.path.join(d, "tiles.tif"), g8, tile=(16, 16))
write_tiff(os.path.join(d, "lzw.tif"), g8, rows=5, comp=5, pred=2)
write_tiff(os.path.join(d, "lzw16be.tif"), g16, tile=(16, 16), comp=5, pred=2, big=True)
write_tiff(os.path.join(d, "deflate.tif"), g16, rows=3, comp=8, pred=2)
write_tiff(os.path.join(d, "packbits.tif"), g8, comp=32773)
