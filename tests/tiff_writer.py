"""Test helper: write multi-page grey TIFFs in the layouts scanners and image
software produce (strips or tiles; none, LZW, Deflate or PackBits; with or
without the horizontal predictor; either byte order), independently of the
C reader in lib/voxel.c.  Run by Debian's /usr/bin/python3 (numpy, zlib).

    write_tiff(path, vol, tile=None, rows=None, comp=1, pred=1, big=False)

vol: uint8 or uint16 array (pages, height, width).
"""
import struct
import zlib

import numpy as np


def lzw(data):
    """TIFF 6.0 LZW (MSB-first, 9-12 bit codes, early change), mirroring
    libtiff's encoder: Clear first, Clear again when the table is full, and
    one phantom table entry before EOI."""
    out = bytearray()
    acc, nacc = 0, 0
    width = 9

    def put(code):
        nonlocal acc, nacc
        acc = acc << width | code
        nacc += width
        while nacc >= 8:
            nacc -= 8
            out.append(acc >> nacc & 0xFF)
        acc &= (1 << nacc) - 1

    def reset():
        return {bytes([i]): i for i in range(256)}, 258

    put(256)
    table, nxt = reset()
    w = b""
    for c in data:
        wc = w + bytes([c])
        if wc in table:
            w = wc
            continue
        put(table[w])
        table[wc] = nxt
        nxt += 1
        if nxt == 4094:
            put(256)
            table, nxt = reset()
            width = 9
        elif nxt > (1 << width) - 1:
            width += 1
        w = bytes([c])
    if w:
        put(table[w])
        nxt += 1
        if nxt > (1 << width) - 1 and width < 12:
            width += 1
    put(257)
    if nacc:
        out.append(acc << (8 - nacc) & 0xFF)
    return bytes(out)


def packbits(data):
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        j = i
        while j + 1 < n and data[j + 1] == data[i] and j - i < 127:
            j += 1
        if j > i:
            out += struct.pack("b", -(j - i)) + data[i:i + 1]
            i = j + 1
            continue
        j = i
        while j < n and j - i < 128 and not (j + 1 < n and data[j + 1] == data[j]):
            j += 1
        j = max(j, i + 1)
        out += struct.pack("b", j - i - 1) + data[i:j]
        i = j
    return bytes(out)


def _encode(raw, comp):
    if comp == 1:
        return raw
    if comp == 5:
        return lzw(raw)
    if comp == 8:
        return zlib.compress(raw)
    if comp == 32773:
        return packbits(raw)
    raise ValueError(comp)


def _predict(a):
    """horizontal differencing along the last axis (modular)"""
    d = a.copy()
    d[..., 1:] = a[..., 1:] - a[..., :-1]
    return d


def write_tiff(path, vol, tile=None, rows=None, comp=1, pred=1, big=False):
    vol = np.asarray(vol)
    pages, h, w = vol.shape
    bps = vol.dtype.itemsize * 8
    e = ">" if big else "<"
    dt = vol.dtype.newbyteorder(e)
    out = bytearray((b"MM\0*" if big else b"II*\0") + struct.pack(e + "I", 0))
    prev_next = 4                      # where the previous "next IFD" goes
    for p in range(pages):
        img = vol[p]
        chunks = []
        if tile:
            tw, tl = tile
            for y0 in range(0, h, tl):
                for x0 in range(0, w, tw):
                    t = np.zeros((tl, tw), vol.dtype)
                    part = img[y0:y0 + tl, x0:x0 + tw]
                    t[:part.shape[0], :part.shape[1]] = part
                    chunks.append(t)
        else:
            rps = rows or h
            for y0 in range(0, h, rps):
                chunks.append(img[y0:y0 + rps])
        data = []
        for c in chunks:
            if pred == 2:
                c = _predict(c)
            data.append(_encode(c.astype(dt).tobytes(), comp))
        offs = []
        for d in data:
            offs.append(len(out))
            out += d
            if len(out) % 2:
                out += b"\0"
        n = len(chunks)
        arr_off = len(out)
        for o in offs:
            out += struct.pack(e + "I", o)
        cnt_off = len(out)
        for d in data:
            out += struct.pack(e + "I", len(d))
        ent = [(256, 4, 1, w), (257, 4, 1, h), (258, 3, 1, bps), (259, 3, 1, comp),
               (262, 3, 1, 1), (277, 3, 1, 1)]
        if tile:
            ent += [(322, 4, 1, tile[0]), (323, 4, 1, tile[1]),
                    (324, 4, n, offs[0] if n == 1 else arr_off),
                    (325, 4, n, len(data[0]) if n == 1 else cnt_off)]
        else:
            ent += [(273, 4, n, offs[0] if n == 1 else arr_off),
                    (278, 4, 1, rows or h),
                    (279, 4, n, len(data[0]) if n == 1 else cnt_off)]
        if pred == 2:
            ent.append((317, 3, 1, 2))
        ent.sort()
        ifd = len(out)
        struct.pack_into(e + "I", out, prev_next, ifd)
        out += struct.pack(e + "H", len(ent))
        for tag, ty, c, v in ent:
            val = struct.pack(e + "HH", v, 0) if ty == 3 and c == 1 else struct.pack(e + "I", v)
            out += struct.pack(e + "HHI", tag, ty, c) + val
        prev_next = len(out)
        out += struct.pack(e + "I", 0)
    open(path, "wb").write(bytes(out))
