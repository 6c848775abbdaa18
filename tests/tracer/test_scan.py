"""The NFF reader's compiled tokenizer (tracer/native/scan.c): the tokens are str.split()'s and
every plain decimal number's value is float()'s, bit for bit."""

from __future__ import annotations

import random
import struct

import numpy as np
import pytest

from tracer.native.scan import DIGITS, NUMBER, scan


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _token(rng: random.Random) -> str:
    pick = rng.randrange(9)
    if pick == 0:
        return repr(rng.uniform(-1e3, 1e3))
    if pick == 1:  # 1 to 17 significant digits, exponents to the ends of the range
        x = rng.uniform(-1, 1) * 10.0 ** rng.randint(-320, 308)
        return f"{x:.{rng.randint(1, 17)}g}"
    if pick == 2:
        return str(rng.randint(-(10**20), 10**20))
    if pick == 3:  # long digit strings: past the 53-bit fast path
        digits = "".join(rng.choice("0123456789") for _ in range(rng.randint(1, 25)))
        return digits + "." + "".join(rng.choice("0123456789") for _ in range(rng.randint(0, 25)))
    if pick == 4:  # any double's repr
        return repr(struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0])
    if pick == 5:
        return rng.choice("+-.") + str(rng.randint(0, 999)) + rng.choice(["", "e5", "E-7", "e+3"])
    if pick == 6:  # not plain decimal numbers: float() may still take some (inf, 1_0)
        return rng.choice(["inf", "-nan", "1_0", "0x10", "1e", "e5", ".", "+", "-", "1.2.3", "1e+",
                           "s", "p", "pp", "c", "ppp", "f", "3x", "--1", "1e5.0"])  # fmt: skip
    if pick == 7:
        return rng.choice(["0", "-0", "0.0", "-0.0", "00012", "1.", ".5", "5e-324", "1e-400"])
    return rng.choice(["2.2250738585072011e-308", "1.7976931348623157e308", "9007199254740993",
                       "4.35679e-10", "0.1000000000000000055511151231257827"])  # fmt: skip


@pytest.mark.parametrize("seed", range(4))
def test_values_are_floats_and_tokens_are_str_split(seed):
    rng = random.Random(seed)
    toks = [_token(rng) for _ in range(20_000)]
    spaces = [" ", "\t", "\n", "\r\n", "\x0b", "\x0c", "\x1c", "\x1f", "  \n "]
    text = rng.choice(["", " \n"]) + "".join(t + rng.choice(spaces) for t in toks)
    text = text[:-1] if rng.random() < 0.5 else text
    start, end, value, flags = scan(text.encode("ascii"))
    assert [text[a:b] for a, b in zip(start.tolist(), end.tolist(), strict=True)] == text.split()
    for tok, v, f in zip(text.split(), value.tolist(), flags.tolist(), strict=True):
        plain = all(c in "0123456789+-.eE" for c in tok) and tok[0] not in "eE"
        try:
            ref = float(tok)
        except ValueError:
            ref = None
        if f & NUMBER:
            assert plain and ref is not None and _bits(v) == _bits(ref), tok
        else:
            assert np.isnan(v) and (ref is None or not plain), tok
        assert bool(f & DIGITS) == tok.isdigit(), tok
        code = {"s": 1, "p": 2, "c": 3, "pp": 4}.get(tok, 0)
        assert f >> 2 == code, tok


def test_empty_and_blank_texts_have_no_tokens():
    for text in (b"", b" ", b"\n\t \x1c"):
        assert len(scan(text)[0]) == 0
