"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as PX4 answers it, for a vehicle without files.

The SITL has no file system to serve, so every request gets PX4's answer for that case
at once, and clients fall back without waiting on their time-outs: MAVProxy asks for
ArduPilot's ``@PARAM/param.pck`` before its parameter download and falls back to
PARAM_REQUEST_LIST on the NAK; QGroundControl treats a NAK as "no such file".

The replies follow PX4's MavlinkFTP: the request's header echoed with ``seq + 1``,
``req_opcode`` the request's opcode, ``opcode`` NAK and the error code in data[0]:

- OpenFileRO, CalcFileCRC32, ListDirectory of a path other than the root: FileNotFound;
- ListDirectory of the root: EndOfFile (an empty directory);
- ReadFile, BurstReadFile, TerminateSession of a session never opened: InvalidSession;
- ResetSessions: ACK;
- anything that writes: FailErrno, EROFS (a read-only file system);
- an unknown opcode, or a header whose size field exceeds the payload: UnknownCommand /
  InvalidDataSize.
"""

from __future__ import annotations

import errno
import struct

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset
MAX_DATA = 251 - HEADER.size  # 239

OP_TERMINATE_SESSION, OP_RESET_SESSIONS, OP_LIST_DIRECTORY, OP_OPEN_FILE_RO = 1, 2, 3, 4
OP_READ_FILE, OP_CREATE_FILE, OP_WRITE_FILE, OP_REMOVE_FILE = 5, 6, 7, 8
OP_CREATE_DIRECTORY, OP_REMOVE_DIRECTORY, OP_OPEN_FILE_WO, OP_TRUNCATE_FILE = 9, 10, 11, 12
OP_RENAME, OP_CALC_FILE_CRC32, OP_BURST_READ_FILE = 13, 14, 15
OP_ACK, OP_NAK = 128, 129

ERR_FAIL_ERRNO, ERR_INVALID_DATA_SIZE, ERR_INVALID_SESSION = 2, 3, 4
ERR_END_OF_FILE, ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 6, 7, 10

_WRITES = (OP_CREATE_FILE, OP_WRITE_FILE, OP_REMOVE_FILE, OP_CREATE_DIRECTORY,
           OP_REMOVE_DIRECTORY, OP_OPEN_FILE_WO, OP_TRUNCATE_FILE, OP_RENAME)
_SESSION_OPS = (OP_READ_FILE, OP_BURST_READ_FILE, OP_TERMINATE_SESSION)
_NAMES = {OP_OPEN_FILE_RO: "OpenFileRO", OP_LIST_DIRECTORY: "ListDirectory",
          OP_CALC_FILE_CRC32: "CalcFileCRC32"}


def reply(msg: mavlink2.MAVLink_message) -> tuple[mavlink2.MAVLink_message, str]:
    """The FILE_TRANSFER_PROTOCOL answer to a request, and a line saying what it was."""
    raw = bytes(msg.payload) + bytes(max(0, 251 - len(msg.payload)))
    seq, session, opcode, size, _req, _burst, _pad, offset = HEADER.unpack_from(raw)
    data = raw[HEADER.size:]
    ack = False
    error: tuple[int, ...]
    if size > MAX_DATA:
        error = (ERR_INVALID_DATA_SIZE,)
    elif opcode == OP_RESET_SESSIONS:
        ack, error = True, ()
    elif opcode in (OP_OPEN_FILE_RO, OP_CALC_FILE_CRC32):
        error = (ERR_FILE_NOT_FOUND,)
    elif opcode == OP_LIST_DIRECTORY:
        path = _path(data, size)
        error = (ERR_END_OF_FILE,) if path in ("", "/", ".") else (ERR_FILE_NOT_FOUND,)
    elif opcode in _SESSION_OPS:
        error = (ERR_INVALID_SESSION,)
    elif opcode in _WRITES:
        error = (ERR_FAIL_ERRNO, errno.EROFS)
    else:
        error = (ERR_UNKNOWN_COMMAND,)
    header = HEADER.pack((seq + 1) % 65536, session, OP_ACK if ack else OP_NAK, len(error),
                         opcode, 0, 0, offset)
    payload = (header + bytes(error)).ljust(251, b"\x00")
    answer = M.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), list(payload))
    name = _NAMES.get(opcode, f"opcode {opcode}")
    what = f"FTP {name} {_path(data, size)!r}" if opcode in _NAMES else f"FTP {name}"
    return answer, f"{what}: {'ACK' if ack else f'NAK {error}'}"


def _path(data: bytes, size: int) -> str:
    return data[:min(size, MAX_DATA)].split(b"\x00", 1)[0].decode("ascii", errors="replace")
