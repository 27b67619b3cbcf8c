"""Wire protocol v1 to the regulator board (docs/wire-protocol.md).

``protocol`` (ids, codes, payload layouts), ``codec`` (framing, CRC, the resynchronising
decoder), ``board`` (the board's behaviour, transport-free) and ``emulator`` (``armctl
emulate``: the board over a pty or TCP, paced at the baud rate, with fault injection).
"""
