"""The frame contract (docs/frames.md) as ctypes structures, with their layout
fingerprints and iceoryx2 type names.

Each structure's canonical layout text is derived from the structure itself (its
`_fields_`, each field's ctypes offset and size), never typed by hand, so the
fingerprint describes exactly what this process sends. `tests/python_package.rs`
compares every fingerprint and text with the Rust types'.
"""

import ctypes
import math

MAGIC = int.from_bytes(b"QLPF", "little")
LAYOUT_VERSION = 4
NO_SEQUENCE = 2**64 - 1

KIND_MEASUREMENT = 1
KIND_ESTIMATE = 2
KIND_COMMAND = 3
KIND_TRUTH = 4
KIND_CONTROL = 5
KIND_TAP_BATCH = 6

FLAG_FINAL = 1 << 0
FLAG_LOCKSTEP = 1 << 1
FLAG_COMMAND_LATE = 1 << 2

VALID_POSITION = 1 << 0

COMMAND_OK = 0
COMMAND_INFEASIBLE = 1

RUN_ARM = 1
RUN_RUN = 2
RUN_STOP = 3
RUN_FAILSAFE = 4

TAP_BATCH_CAPACITY = 128

F64x3 = ctypes.c_double * 3

_NUMBER_NAMES = {
    ctypes.c_uint16: "u16",
    ctypes.c_uint32: "u32",
    ctypes.c_uint64: "u64",
    ctypes.c_double: "f64",
}


def _type_text(ty):
    """A field's type as the canonical text writes it: `f64`, `f64[3][4]`, a struct's name."""
    dims = ""
    while issubclass(ty, ctypes.Array):
        dims += f"[{ty._length_}]"
        ty = ty._type_
    if ty in _NUMBER_NAMES:
        return _NUMBER_NAMES[ty] + dims
    if issubclass(ty, ctypes.Structure):
        return _layout_name(ty) + dims
    raise TypeError(f"{ty.__name__} is not a frame field type (u16, u32, u64, f64, a frame struct)")


def _innermost(ty):
    while issubclass(ty, ctypes.Array):
        ty = ty._type_
    return ty


def _layout_name(struct):
    return getattr(struct, "LAYOUT_NAME", struct.__name__)


def _struct_line(struct):
    fields = sorted(
        ((name, ty, getattr(struct, name).offset) for name, ty in struct._fields_),
        key=lambda f: f[2],
    )
    body = "".join(f"{name}:{_type_text(ty)}@{offset};" for name, ty, offset in fields)
    return f"{_layout_name(struct)}={ctypes.sizeof(struct)}/{ctypes.alignment(struct)}:{body}"


def layout_lines(struct):
    """The lines of `struct`'s canonical text: itself, then every struct it contains,
    depth first in offset order, each once."""
    seen, lines = set(), []

    def visit(s):
        if _layout_name(s) in seen:
            return
        seen.add(_layout_name(s))
        lines.append(_struct_line(s))
        for name, ty in sorted(s._fields_, key=lambda f: getattr(s, f[0]).offset):
            inner = _innermost(ty)
            if issubclass(inner, ctypes.Structure):
                visit(inner)

    visit(struct)
    return lines


def layout_text(struct):
    """The canonical layout text: every line, each ended by a newline."""
    return "".join(line + "\n" for line in layout_lines(struct))


def fnv1a64(data):
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) % 2**64
    return h


def fingerprint(struct):
    """16 lowercase hex digits of FNV-1a 64 over the canonical text."""
    return f"{fnv1a64(layout_text(struct).encode('ascii')):016x}"


def type_name(struct):
    """The iceoryx2 type name: `quadloop::<frame>/v4/<fingerprint>`."""
    return f"quadloop::{_layout_name(struct)}/v{LAYOUT_VERSION}/{fingerprint(struct)}"


class _Frame(ctypes.Structure):
    """A frame: iceoryx2's Python binding names the payload type by `type_name()`."""

    @classmethod
    def type_name(cls):
        return type_name(cls)


class FrameHeader(ctypes.Structure):
    _fields_ = [
        ("magic", ctypes.c_uint32),
        ("layout_version", ctypes.c_uint16),
        ("kind", ctypes.c_uint16),
        ("flags", ctypes.c_uint32),
        ("compute_ns", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("sample_time_ns", ctypes.c_uint64),
        ("publish_time_ns", ctypes.c_uint64),
    ]


class MeasurementFrame(_Frame):
    KIND = KIND_MEASUREMENT
    _fields_ = [
        ("header", FrameHeader),
        ("position", F64x3),
        ("attitude", F64x3),
        ("attitude_rate", F64x3),
        ("valid", ctypes.c_uint32),
        ("saturation", ctypes.c_uint32),
        ("applied_command_sequence", ctypes.c_uint64),
        ("applied_snap_command", F64x3),
    ]


class EstimateFrame(_Frame):
    KIND = KIND_ESTIMATE
    _fields_ = [
        ("header", FrameHeader),
        ("chains", (ctypes.c_double * 4) * 3),
        ("measurement_sequence", ctypes.c_uint64),
        ("interval_s", ctypes.c_double),
    ]


class CommandFrame(_Frame):
    KIND = KIND_COMMAND
    _fields_ = [
        ("header", FrameHeader),
        ("tau1", ctypes.c_double),
        ("tau1_dot", ctypes.c_double),
        ("tau1_ddot", ctypes.c_double),
        ("tau2", ctypes.c_double),
        ("tau3", ctypes.c_double),
        ("snap_command", F64x3),
        ("attitude_estimate", ctypes.c_double * 4),
        ("estimate_sequence", ctypes.c_uint64),
        ("saturation", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
    ]


class TruthFrame(_Frame):
    KIND = KIND_TRUTH
    _fields_ = [
        ("header", FrameHeader),
        ("state", ctypes.c_double * 12),
        ("tau4", ctypes.c_double),
        ("tick_lateness_ns", ctypes.c_uint64),
        ("previous_command_received_ns", ctypes.c_uint64),
    ]


class ControlFrame(_Frame):
    KIND = KIND_CONTROL
    _fields_ = [
        ("header", FrameHeader),
        ("command", ctypes.c_uint32),
        ("reason", ctypes.c_uint32),
    ]


def _tap_batch(frame):
    class TapBatch(_Frame):
        KIND = KIND_TAP_BATCH
        LAYOUT_NAME = f"TapBatch<{frame.__name__}>"
        FRAME = frame
        _fields_ = [
            ("header", FrameHeader),
            ("count", ctypes.c_uint32),
            ("frame_kind", ctypes.c_uint16),
            ("reserved", ctypes.c_uint16),
            ("frames", frame * TAP_BATCH_CAPACITY),
        ]

    TapBatch.__name__ = TapBatch.__qualname__ = f"TapBatch{frame.__name__}"
    return TapBatch


TapBatchMeasurement = _tap_batch(MeasurementFrame)
TapBatchEstimate = _tap_batch(EstimateFrame)
TapBatchCommand = _tap_batch(CommandFrame)
TapBatchTruth = _tap_batch(TruthFrame)

ALL_FRAMES = [
    MeasurementFrame,
    EstimateFrame,
    CommandFrame,
    TruthFrame,
    ControlFrame,
    TapBatchMeasurement,
    TapBatchEstimate,
    TapBatchCommand,
    TapBatchTruth,
]


def header(kind, sequence, sample_time_ns, flags=0, compute_ns=0, publish_time_ns=0):
    """A header with this layout's magic and version."""
    return FrameHeader(
        magic=MAGIC,
        layout_version=LAYOUT_VERSION,
        kind=kind,
        flags=flags,
        compute_ns=min(compute_ns, 2**32 - 1),
        sequence=sequence,
        sample_time_ns=sample_time_ns,
        publish_time_ns=publish_time_ns,
    )


REJECTION_REASONS = ["bad_magic", "bad_version", "wrong_kind", "non_finite", "stale_sequence", "bad_shape"]


class FrameCounters:
    """What a consumer checks of each frame (docs/frames.md, What a consumer checks),
    counted as the Rust processes count it, in their report's shape."""

    def __init__(self):
        self.received = 0
        self.accepted = 0
        self.rejected_by_reason = dict.fromkeys(REJECTION_REASONS, 0)
        self.missing = 0
        self.gaps = 0
        self.last_sequence = None

    def check(self, frame, floats):
        """True if `frame` (of its class's kind) is accepted; `floats` are the values
        that must be finite."""
        self.received += 1
        h = frame.header
        reason = None
        if h.magic != MAGIC:
            reason = "bad_magic"
        elif h.layout_version != LAYOUT_VERSION:
            reason = "bad_version"
        elif h.kind != type(frame).KIND:
            reason = "wrong_kind"
        elif not all(math.isfinite(v) for v in floats):
            reason = "non_finite"
        elif self.last_sequence is not None and h.sequence <= self.last_sequence:
            reason = "stale_sequence"
        if reason is not None:
            self.rejected_by_reason[reason] += 1
            return False
        expected = 0 if self.last_sequence is None else self.last_sequence + 1
        if h.sequence > expected:
            self.missing += h.sequence - expected
            self.gaps += 1
        self.last_sequence = h.sequence
        self.accepted += 1
        return True

    def reject(self, reason):
        """Counts a frame rejected for `reason` before `check` (a control frame's command)."""
        self.received += 1
        self.rejected_by_reason[reason] += 1

    def report(self):
        return {
            "received": self.received,
            "accepted": self.accepted,
            "rejected": sum(self.rejected_by_reason.values()),
            "rejected_by_reason": dict(sorted(self.rejected_by_reason.items())),
            "missing": self.missing,
            "gaps": self.gaps,
        }
