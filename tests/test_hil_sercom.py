"""SerCom codec (SPEC §2): encoding, strict reply parsing, the command table."""

import pytest

from hil.sercom import (
    COMMANDS,
    ProtocolError,
    SerComError,
    encode,
    encode_reply,
    parse_command,
    parse_reply,
)


def test_encode_examples():
    assert encode("D", 5, -5) == b"D,5,-5\r"
    assert encode("H") == b"H\r"
    assert encode("G", 0, -(2**31)) == b"G,0,-2147483648\r"
    assert encode("L", 1, 2) == b"L,1,2\r"
    assert encode("D", 3.0, -127) == b"D,3,-127\r"  # an integral float is an integer


@pytest.mark.parametrize("args", [
    ("D", 128, 0), ("D", 0, -128), ("D", 1.5, 0), ("D", "5", 0), ("D", True, 0),
    ("D", float("nan"), 0), ("D", 5), ("D", 5, 5, 5), ("H", 1), ("G", 2**31, 0),
    ("P", 256, 0), ("I", 6), ("L", 2, 0), ("X",), ("d", 1, 1), ("",),
])
def test_encode_rejects(args):
    with pytest.raises(SerComError):
        encode(*args)


def test_errors_are_value_errors():
    assert issubclass(SerComError, ValueError)
    assert issubclass(ProtocolError, SerComError)


def test_reply_field_counts():
    counts = {k: c.n_reply for k, c in COMMANDS.items()}
    assert counts["N"] == counts["O"] == 8
    assert counts["K"] == 6
    assert counts["H"] == counts["E"] == counts["B"] == 2
    assert counts["I"] == 1
    assert all(counts[k] == 0 for k in "ACDFGJLP")


def test_parse_good_replies():
    assert parse_reply("H", b"h,12,-3\r\n") == (12, -3)
    assert parse_reply("D", b"d\r\n") == ()
    assert parse_reply("D", "d") == ()
    assert parse_reply("N", b"n,0,1,2,3,4,5,6,1023") == (0, 1, 2, 3, 4, 5, 6, 1023)
    assert parse_reply("B", b"b,5.02,5.01\r\n") == ("5.02", "5.01")
    assert parse_reply("E", b"e,-127,127") == (-127, 127)
    assert parse_reply("H", b"h,-2147483648,2147483647") == (-(2**31), 2**31 - 1)
    assert parse_reply("K", b"k,0,0,0,0,0,0") == (0,) * 6


@pytest.mark.parametrize("cmd,line", [
    ("H", b"H,1,2"),                    # upper case: an echo, not a reply
    ("H", b"e,1,2"),                    # another command's reply
    ("H", b"h,1"),                      # too few fields
    ("H", b"h,1,2,3"),                  # too many
    ("H", b"h,1,2,"),                   # empty trailing field
    ("H", b"h,1.5,2"),                  # not an integer
    ("H", b"h, 1,2"),                   # stray space
    ("H", b"h,2147483648,0"),           # beyond 32 bits
    ("N", b"n,0,0,0,0,0,0,0,1024"),     # beyond 10 bits
    ("N", b"n,0,0,0,0,0,0,0,-1"),
    ("O", b"o,0,0,0,0,0,0,0"),          # seven values
    ("E", b"e,128,0"),                  # beyond the speed range
    ("D", b"d,0"),
    ("D", b"z,Protocol error"),
    ("D", b"Command not found"),
    ("B", b"Khepera BIOS rev 5.02"),
    ("H", b"h,1\xff,2"),                # line noise
    ("H", b""),
    ("B", b"b,5.02"),
])
def test_parse_rejects(cmd, line):
    with pytest.raises(ProtocolError):
        parse_reply(cmd, line)


def test_parse_error_message_is_one_line():
    with pytest.raises(ProtocolError) as info:
        parse_reply("N", b"n,1,2\r\n")
    msg = str(info.value)
    assert "\n" not in msg and "N" in msg and "2 fields" in msg


def test_reply_roundtrip_and_commands():
    for cmd, values in (("H", (7, -9)), ("N", tuple(range(8))), ("D", ()),
                        ("B", ("5.02", "5.01"))):
        assert parse_reply(cmd, encode_reply(cmd, *values)) == values
    assert encode_reply("H", 1, 2) == b"h,1,2\r\n"
    assert parse_command(b"D,5,-5\r") == ("D", (5, -5))
    assert parse_command(b"N\n") == ("N", ())
    for bad in (b"", b"X", b"D,5", b"D,500,0", b"D,a,b", b"H,1"):
        with pytest.raises(ProtocolError):
            parse_command(bad)
    with pytest.raises(SerComError):
        encode_reply("N", 1, 2)
