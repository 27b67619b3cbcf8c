"""Wire protocol v1 to the regulator board (docs/wire-protocol.md).

``protocol`` (ids, codes, payload layouts) and ``codec`` (framing, CRC, the resynchronising
decoder). The board's behaviour and its emulator live in ``armctl.sim`` (``board``,
``emulator``).
"""
