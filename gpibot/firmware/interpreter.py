"""Run a parsed PBASIC 2.5 program as a BASIC Stamp 2 would, in caller-supplied time.

`Stamp` resolves the program's names, lays its variables out in the BS2's 32-byte register
file (INS, OUTS, DIRS, then 26 bytes of variables, allocated as the tokenizer does: words,
then bytes, nibbles and bits), builds its 2 KB EEPROM image from the DATA statements, and
compiles every statement into a Python closure that does the work and adds the statement's
cost (`gpibot.firmware.timing`) to the Stamp's clock `t` (s).

The outside world is reached through four things:

* serial input: `receive(start_s, byte)` queues a byte whose start bit begins at `start_s`
  on the serial input pins (`rx_pins`). There is no receive buffer: ``SERIN`` sees a byte
  only if it was listening when the byte's start bit began; every other byte is lost and
  counted (`bytes_lost`). The ``SERIN`` timeout is an inactivity timeout: it restarts at
  the end of every byte received;
* serial output: bytes ``SEROUT`` (and ``DEBUG``, pin 16) send on `tx_pins`, with the time
  (s) their stop bit ends, in `output` (a heap; `pop_output(t)` takes those due by `t`);
* pins: `set_input(pin, level, at)` drives an input pin (``INx``), now or from time `at`;
  every ``PULSOUT`` calls `on_pulse(start_s, pin, units)` (units of 2 us);
* ``DEBUG`` text is kept in `debug` (bytes).

`run_until(t)` executes statements while the Stamp's clock is at or before `t`. A statement
that starts before `t` runs whole, so the clock may end a little past `t`; ``SERIN`` is the
only statement that waits on the outside, and it suspends (to resume on the next call) when
the bytes it needs have not arrived by `t`. The caller promises that every byte starting
before `t` has been given to `receive` by then.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from gpibot.firmware import timing
from gpibot.firmware.arith import COMPARE, MASK, binary, unary
from gpibot.firmware.model import (
    Binary,
    Compare,
    ConDecl,
    DataDecl,
    Expr,
    FirmwareError,
    Index,
    IOItem,
    Logic,
    Modified,
    Name,
    Not,
    Num,
    PinDecl,
    Pos,
    Program,
    Statement,
    Unary,
    VarDecl,
    tokens_in,
)

RAM_BYTES = 32  # INS, OUTS, DIRS (6 bytes), then the 26 bytes of variables
USER_START_BITS = 48
EEPROM_BYTES = 2048
GOSUB_DEPTH = 4  # BS2: GOSUBs nest 4 deep; a fifth loses the oldest return address
BAUD_TOLERANCE = 0.03  # a UART a few per cent off still frames bytes correctly
SIZE_BITS = {"WORD": 16, "BYTE": 8, "NIB": 4, "BIT": 1}
BLOCKED = -1
# What HIGH, LOW, ... do to the pin's bit of OUTS (register byte 2) and DIRS (4): set (1),
# clear (0) or flip (None); a register not listed is left alone.
PIN_EFFECTS: dict[str, tuple[tuple[int, int | None], ...]] = {
    "HIGH": ((2, 1), (4, 1)), "LOW": ((2, 0), (4, 1)), "TOGGLE": ((2, None), (4, 1)),
    "INPUT": ((4, 0),), "OUTPUT": ((4, 1),), "REVERSE": ((4, None),),
}

Value = Callable[[], int]
Store = Callable[[int], None]


@dataclass(frozen=True)
class Cell:
    """A variable's place in RAM: bit offset, width in bits, number of elements."""

    offset: int
    width: int
    count: int = 1


def _registers() -> dict[str, Cell]:
    """The BS2's predefined names: INS/OUTS/DIRS and their parts, W0..W12, B0..B25."""
    out: dict[str, Cell] = {}
    for base, prefix in ((0, "IN"), (16, "OUT"), (32, "DIR")):
        out[prefix + "S"] = Cell(base, 16)
        out[prefix + "L"] = Cell(base, 8)
        out[prefix + "H"] = Cell(base + 8, 8)
        for k, letter in enumerate("ABCD"):
            out[prefix + letter] = Cell(base + 4 * k, 4)
        for k in range(16):
            out[f"{prefix}{k}"] = Cell(base + k, 1)
    for k in range(13):
        out[f"W{k}"] = Cell(USER_START_BITS + 16 * k, 16)
    for k in range(26):
        out[f"B{k}"] = Cell(USER_START_BITS + 8 * k, 8)
    return out


REGISTERS = _registers()
PREDEFINED = {"CR": 13, "LF": 10, "CLS": 0, "HOME": 1, "BELL": 7, "BKSP": 8, "TAB": 9}


def _modifier(cell: Cell, mod: str, pos: Pos) -> Cell:
    w = cell.width
    table: dict[str, tuple[int, int]] = {
        "LOWBYTE": (0, 8), "BYTE0": (0, 8), "HIGHBYTE": (8, 8), "BYTE1": (8, 8),
        "LOWNIB": (0, 4), "HIGHNIB": (w - 4, 4), "LOWBIT": (0, 1), "HIGHBIT": (w - 1, 1),
    }
    for k in range(4):
        table[f"NIB{k}"] = (4 * k, 4)
    for k in range(16):
        table[f"BIT{k}"] = (k, 1)
    if mod not in table:
        raise FirmwareError(pos, f"unknown modifier .{mod}")
    shift, width = table[mod]
    if shift < 0 or shift + width > w:
        raise FirmwareError(pos, f".{mod} does not fit in a {w}-bit variable")
    return Cell(cell.offset + shift, width)


class _Serin:
    """A SERIN under way: since when it listens, when it gives up, and where it is in its
    input list."""

    def __init__(self, listen: float, wait: float, byte_s: float, heard: bool) -> None:
        self.listen = listen
        self.wait = wait  # the inactivity timeout (s)
        self.deadline = listen + wait
        self.byte_s = byte_s
        self.heard = heard  # whether its baudmode and pin hear the host's line
        self.item = 0
        self.matched = 0  # WAIT: values matched so far
        self.count = -1  # STR/SKIP: bytes still to take (-1: not started)
        self.taken = 0  # STR: bytes stored so far
        self.number = -1  # DEC/HEX/BIN: value of the digits so far (-1: no digit yet)


class Stamp:
    """A BS2 running `program` (see the module docstring). `overrides` replace CON values by
    name before anything is derived from them; `start` is the time (s) of reset; `scale`
    multiplies every statement's cost (1.5: a Stamp 1.5 times slower), but not pulse
    widths, pauses or serial bytes, which the Stamp's hardware times."""

    def __init__(self, program: Program, *, overrides: dict[str, int] | None = None,
                 start: float = 0.0, scale: float = 1.0, rx_pins: tuple[int, ...] = (0, 16),
                 tx_pins: tuple[int, ...] = (1, 16), line_baud: float = 9600.0,
                 on_pulse: Callable[[float, int, int], None] | None = None,
                 on_output: Callable[[float, int], None] | None = None) -> None:
        self.program = program
        self.t = start
        self.pc = 0
        self.halted = False
        self.mem = bytearray(RAM_BYTES)
        self.inputs = 0  # levels driven onto the pins from outside (bit per pin)
        self._input_changes: list[tuple[float, int, int, bool]] = []  # heap: (t, order, pin, level)
        self.scale = scale
        self._jump_s = timing.JUMP_S * scale
        self.eeprom = bytearray(EEPROM_BYTES)
        # Bytes WRITE has stored, per EEPROM address: the wear (a BS2's EEPROM is rated
        # for 10 million writes a byte, timing.py [BSM]).
        self.eeprom_writes: dict[int, int] = {}
        self.debug = bytearray()
        self.output: list[tuple[float, int, int]] = []  # heap: (time s, order, byte)
        self.rx: deque[tuple[float, int]] = deque()
        self.rx_pins = rx_pins
        self.tx_pins = tx_pins
        self.line_baud = line_baud
        self.on_pulse = on_pulse
        self.on_output = on_output
        self.bytes_lost = 0  # bytes that arrived while no SERIN listened
        self.bytes_unheard = 0  # bytes sent or received at a baudmode the line does not run
        self.statements = 0
        self._order = 0
        self._stack: list[int] = []
        self._for_down: dict[int, bool] = {}
        self._serin: _Serin | None = None
        self.constants: dict[str, int] = dict(PREDEFINED)
        self.pins: dict[str, int] = {}
        self.cells: dict[str, Cell] = dict(REGISTERS)
        self._declare(dict(overrides or {}))
        self._code = [self._compile(st, k) for k, st in enumerate(program.statements)]
        # Past its last statement a BS2 program ends, as if with END.
        last = program.statements[-1].pos.line if program.statements else 1
        self._code.append(self._compile(Statement(Pos(program.file, last, 1), "END"),
                                        len(program.statements)))

    # ---- the outside -------------------------------------------------------------------

    def receive(self, start_s: float, byte: int) -> None:
        """A byte on the serial input whose start bit begins at `start_s` (s)."""
        self.rx.append((start_s, byte & 0xFF))

    def set_input(self, pin: int, level: bool, at: float | None = None) -> None:
        """Drive input pin `pin` (0..15) high or low from outside: now, or from time `at`
        (s) on the Stamp's clock."""
        if at is not None:
            heapq.heappush(self._input_changes, (at, self._order, pin, level))
            self._order += 1
            return
        if level:
            self.inputs |= 1 << pin
        else:
            self.inputs &= ~(1 << pin)

    def input_level(self, pin: int) -> bool:
        """The level driven onto `pin` from outside, now on the Stamp's clock."""
        return bool(self._levels() >> pin & 1)

    def _levels(self) -> int:
        """The outside levels on the pins now, after any change scheduled by now."""
        changes = self._input_changes
        while changes and changes[0][0] <= self.t:
            _, _, pin, level = heapq.heappop(changes)
            self.set_input(pin, level)
        return self.inputs

    def pop_output(self, t: float) -> list[tuple[float, int]]:
        """The bytes sent to the host whose stop bit has ended by `t`, as (time s, byte)."""
        out = []
        while self.output and self.output[0][0] <= t:
            when, _, b = heapq.heappop(self.output)
            out.append((when, b))
        return out

    def next_output_time(self) -> float | None:
        return self.output[0][0] if self.output else None

    def variable(self, name: str) -> int:
        """The value of the program's variable (or register) `name`, as the Stamp holds it."""
        cell = self.cells.get(name.upper())
        if cell is None:
            raise KeyError(f"{self.program.file}: no variable named {name}")
        return self._reader(cell, Pos(self.program.file, 0, 0))()

    def constant(self, name: str, default: int | None = None) -> int:
        """The value of the program's constant `name` (after overrides)."""
        value = self.constants.get(name.upper(), default)
        if value is None:
            raise KeyError(f"{self.program.file}: no constant named {name}")
        return value

    @property
    def outs(self) -> int:
        return self.mem[2] | self.mem[3] << 8

    @property
    def dirs(self) -> int:
        return self.mem[4] | self.mem[5] << 8

    def reset(self, t: float) -> None:
        """Reset at time `t` (s), as the reset pin, a brown-out or a power cycle does: the
        RAM (variables, OUTS, DIRS) clears and the program starts again from its first
        statement; the EEPROM keeps what WRITE stored there. Bytes on their way out and
        a SERIN in progress are cut off."""
        self.t = t
        self.pc = 0
        self.halted = False
        self.mem[:] = bytes(RAM_BYTES)
        self.output.clear()
        self.rx.clear()
        self._stack.clear()
        self._for_down.clear()
        self._serin = None

    @property
    def eeprom_bytes_written(self) -> int:
        """Bytes WRITE has stored since the program was loaded (across resets)."""
        return sum(self.eeprom_writes.values())

    def run_until(self, t: float) -> None:
        """Execute statements while the clock is at or before `t` (s); see the module doc."""
        code = self._code
        while self.t <= t and not self.halted:
            nxt = code[self.pc](t)
            if nxt == BLOCKED:
                return
            self.pc = nxt
            self.statements += 1

    # ---- declarations --------------------------------------------------------------------

    def _declare(self, overrides: dict[str, int]) -> None:
        unknown = {k.upper() for k in overrides} - {d.name for d in self.program.declarations
                                                   if isinstance(d, ConDecl)}
        if unknown:
            raise FirmwareError(Pos(self.program.file, 0, 0), "no CON named "
                                f"{', '.join(sorted(unknown))} to override")
        upper = {k.upper(): v & MASK for k, v in overrides.items()}
        self._variables = {d.name for d in self.program.declarations if isinstance(d, VarDecl)}
        data_at = 0
        sized: list[VarDecl] = []
        aliases: list[VarDecl] = []
        for d in self.program.declarations:
            if isinstance(d, ConDecl):
                self._fresh(d.name, d.pos)
                self.constants[d.name] = upper.get(d.name, self._const(d.value))
            elif isinstance(d, PinDecl):
                self._fresh(d.name, d.pos)
                pin = self._const(d.pin)
                if pin > 15:
                    raise FirmwareError(d.pos, f"PIN {d.name}: expected 0..15, got {pin}")
                self.pins[d.name] = pin
            elif isinstance(d, DataDecl):
                data_at = self._data(d, data_at)
            else:
                self._fresh(d.name, d.pos)
                (sized if d.size else aliases).append(d)
        bit = USER_START_BITS
        for size in ("WORD", "BYTE", "NIB", "BIT"):
            for d in (v for v in sized if v.size == size):
                count = self._const(d.count) if d.count is not None else 1
                if count < 1:
                    raise FirmwareError(d.pos, f"{d.name}: an array needs 1 or more elements")
                width = SIZE_BITS[size]
                self.cells[d.name] = Cell(bit, width, count)
                bit += width * count
                if bit > 8 * RAM_BYTES:
                    raise FirmwareError(d.pos, f"{d.name}: out of variable space (the BS2 "
                                               "has 26 bytes)")
        for d in aliases:
            assert d.alias is not None
            self.cells[d.name] = self._alias(d.alias, d.name)

    def _fresh(self, name: str, pos: Pos) -> None:
        if name in self.constants or name in self.pins or name in self.cells or \
                name in self.program.labels:
            raise FirmwareError(pos, f"{name} is already defined")

    def _alias(self, e: Expr, name: str) -> Cell:
        if isinstance(e, Name) and e.key in self.cells:
            return self.cells[e.key]
        if isinstance(e, Name) and e.key in self.pins:
            return REGISTERS[f"IN{self.pins[e.key]}"]
        if isinstance(e, Modified):
            return _modifier(self._alias(e.base, name), e.modifier, e.pos)
        if isinstance(e, Index):
            base = self._alias(e.base, name)
            k = self._const(e.index)
            return Cell(base.offset + k * base.width, base.width)
        raise FirmwareError(e.pos, f"{name} VAR: expected Word, Byte, Nib, Bit or a variable")

    def _data(self, d: DataDecl, at: int) -> int:
        if d.label is not None:
            self._fresh(d.label, d.pos)
            self.constants[d.label] = at
        for item in d.items:
            if item.address is not None:
                at = self._const(item.address)
                continue
            if item.reserve is not None:
                at += self._const(item.reserve)
                continue
            data = item.text if item.text is not None else (
                self._const(item.value).to_bytes(2, "little") if item.word
                else bytes([self._const(item.value) & 0xFF]))
            if at + len(data) > EEPROM_BYTES:
                raise FirmwareError(item.pos, "DATA runs past the 2 KB EEPROM")
            self.eeprom[at:at + len(data)] = data
            at += len(data)
        if d.label is not None and d.label not in self.constants:
            self.constants[d.label] = at
        return at

    def _const(self, e: Expr | None) -> int:
        assert e is not None
        fn, value = self._expr(e, constant=True)
        return value if value is not None else fn()

    # ---- expressions -----------------------------------------------------------------------

    def _reader(self, cell: Cell, pos: Pos) -> Value:
        mem, off, w = self.mem, cell.offset, cell.width
        if off + w > 8 * RAM_BYTES:
            raise FirmwareError(pos, "beyond the end of RAM")
        i, s = off >> 3, off & 7
        if off < 16:
            def ins() -> int:
                dirs = mem[4] | mem[5] << 8
                level = ((mem[2] | mem[3] << 8) & dirs) | (self._levels() & ~dirs)
                return (level >> off) & ((1 << w) - 1)
            return ins
        if w == 16:
            return lambda: mem[i] | mem[i + 1] << 8
        if w == 8:
            return lambda: mem[i]
        m = (1 << w) - 1
        return lambda: (mem[i] >> s) & m

    def _writer(self, cell: Cell, pos: Pos) -> Store:
        mem, off, w = self.mem, cell.offset, cell.width
        if off < 16:
            raise FirmwareError(pos, "INS (IN0..IN15, INA, INL...) is read-only")
        if off + w > 8 * RAM_BYTES:
            raise FirmwareError(pos, "beyond the end of RAM")
        i, s = off >> 3, off & 7
        if w == 16:
            def word(v: int) -> None:
                mem[i] = v & 0xFF
                mem[i + 1] = (v >> 8) & 0xFF
            return word
        if w == 8:
            def byte(v: int) -> None:
                mem[i] = v & 0xFF
            return byte
        m = (1 << w) - 1
        keep = ~(m << s) & 0xFF

        def part(v: int) -> None:
            mem[i] = (mem[i] & keep) | ((v & m) << s)
        return part

    def _place(self, e: Expr) -> tuple[Cell, Expr | None]:
        """The RAM cell `e` names, and the index expression of an array element."""
        if isinstance(e, Name):
            if e.key in self.cells:
                return self.cells[e.key], None
            if e.key in self.pins:
                return REGISTERS[f"IN{self.pins[e.key]}"], None
            raise FirmwareError(e.pos, f"{e.name} is not a variable")
        if isinstance(e, Index):
            base, inner = self._place(e.base)
            if inner is not None:
                raise FirmwareError(e.pos, "an element of an element")
            return base, e.index
        if isinstance(e, Modified):
            base, index = self._place(e.base)
            if index is not None:
                raise FirmwareError(e.pos, "a modifier on an array element with a variable "
                                           "index is not supported")
            return _modifier(base, e.modifier, e.pos), None
        raise FirmwareError(e.pos, "expected a variable")

    def _element(self, e: Expr, write: bool) -> Callable[[], Cell] | Cell:
        cell, index = self._place(e)
        if index is None:
            return cell
        fn, k = self._expr(index)
        if k is not None:
            return Cell(cell.offset + k * cell.width, cell.width)
        file, pos = self.program.file, e.pos

        def at() -> Cell:
            c = Cell(cell.offset + fn() * cell.width, cell.width)
            if c.offset + c.width > 8 * RAM_BYTES or (write and c.offset < 16):
                raise FirmwareError(pos, f"index {fn()} runs past the end of RAM ({file})")
            return c
        return at

    def read_var(self, e: Expr) -> Value:
        """A closure reading the variable `e` (array elements, modifiers, registers)."""
        place = self._element(e, write=False)
        if isinstance(place, Cell):
            return self._reader(place, e.pos)
        mem = self.mem
        inputs = self._reader(Cell(0, 16), e.pos)

        def dynamic() -> int:
            c = place()
            if c.offset < 16:
                return (inputs() >> c.offset) & ((1 << c.width) - 1)
            i, s = c.offset >> 3, c.offset & 7
            if c.width == 16:
                return mem[i] | mem[i + 1] << 8
            return (mem[i] >> s) & ((1 << c.width) - 1)
        return dynamic

    def write_var(self, e: Expr) -> Store:
        """A closure storing into `e`, truncated to its width (Byte, Nib, Bit)."""
        if isinstance(e, Name) and e.key in self.pins:
            return self._writer(REGISTERS[f"OUT{self.pins[e.key]}"], e.pos)
        place = self._element(e, write=True)
        if isinstance(place, Cell):
            return self._writer(place, e.pos)
        mem = self.mem

        def dynamic(v: int) -> None:
            c = place()
            i, s = c.offset >> 3, c.offset & 7
            if c.width == 16:
                mem[i] = v & 0xFF
                mem[i + 1] = (v >> 8) & 0xFF
                return
            m = (1 << c.width) - 1
            mem[i] = (mem[i] & ~(m << s) & 0xFF) | ((v & m) << s)
        return dynamic

    def _expr(self, e: Expr, constant: bool = False) -> tuple[Value, int | None]:
        """Compile `e`: a closure, and its value if it is constant."""
        if isinstance(e, Num):
            v = e.value & MASK
            return (lambda: v), v
        if isinstance(e, Name) and e.key in self.constants:
            v = self.constants[e.key]
            return (lambda: v), v
        if isinstance(e, Name) and e.key in self.program.labels:
            raise FirmwareError(e.pos, f"label {e.name} used as a value")
        if isinstance(e, (Name, Index, Modified)):
            if isinstance(e, Name) and e.key not in self.cells and e.key not in self.pins \
                    and e.key not in self._variables:
                raise FirmwareError(e.pos, f"unknown name {e.name}")
            if constant:
                raise FirmwareError(e.pos, "expected a constant (a number, a CON or a DATA "
                                           "label), found a variable")
            return self.read_var(e), None
        if isinstance(e, Unary):
            fa, ka = self._expr(e.operand, constant)
            op = e.op
            if ka is not None:
                v = unary(op, ka)
                return (lambda: v), v
            if op == "-":
                return (lambda: -fa() & MASK), None
            return (lambda: unary(op, fa())), None
        if isinstance(e, Binary):
            return self._binary(e, constant)
        if isinstance(e, Compare):
            fa, ka = self._expr(e.left, constant)
            fb, kb = self._expr(e.right, constant)
            test = COMPARE[e.op]
            if ka is not None and kb is not None:
                v = int(test(ka, kb))
                return (lambda: v), v
            if kb is not None:
                return (lambda: int(test(fa(), kb))), None
            return (lambda: int(test(fa(), fb()))), None
        if isinstance(e, Not):
            fa, ka = self._expr(e.operand, constant)
            if ka is not None:
                v = int(ka == 0)
                return (lambda: v), v
            return (lambda: int(fa() == 0)), None
        assert isinstance(e, Logic)
        fa, ka = self._expr(e.left, constant)
        fb, kb = self._expr(e.right, constant)
        if e.op == "AND":
            return (lambda: int(bool(fa()) and bool(fb()))), None
        if e.op == "OR":
            return (lambda: int(bool(fa()) or bool(fb()))), None
        return (lambda: int(bool(fa()) != bool(fb()))), None

    def _binary(self, e: Binary, constant: bool) -> tuple[Value, int | None]:
        fa, ka = self._expr(e.left, constant)
        fb, kb = self._expr(e.right, constant)
        op = e.op
        if ka is not None and kb is not None:
            v = binary(op, ka, kb)
            return (lambda: v), v
        # The firmware's hot operators get closures of their own; the rest share _arith.
        if kb is not None:
            if op == "+":
                return (lambda: (fa() + kb) & MASK), None
            if op == "-":
                return (lambda: (fa() - kb) & MASK), None
            if op == "*":
                return (lambda: (fa() * kb) & MASK), None
            if op == "//" and kb:
                return (lambda: fa() % kb), None
            if op == "&":
                return (lambda: fa() & kb), None
            if op == "MAX":
                return (lambda: min(fa(), kb)), None
            return (lambda: binary(op, fa(), kb)), None
        if op == "+":
            return (lambda: (fa() + fb()) & MASK), None
        if op == "-":
            return (lambda: (fa() - fb()) & MASK), None
        return (lambda: binary(op, fa(), fb())), None

    def _pin(self, e: Expr | None, limit: int = 15) -> Value:
        """A pin argument: a PIN name means its number here, not its input."""
        assert e is not None
        if isinstance(e, Name) and e.key in self.pins:
            v = self.pins[e.key]
            return lambda: v
        fn, k = self._expr(e)
        if k is not None and k > limit:
            raise FirmwareError(e.pos, f"pin {k}: expected 0..{limit}")
        return fn

    # ---- statements ----------------------------------------------------------------------

    def _label(self, st: Statement, name: str) -> int:
        if name not in self.program.labels:
            raise FirmwareError(st.pos, f"undefined label {name}")
        return self.program.labels[name]

    def _compile(self, st: Statement, k: int) -> Callable[[float], int]:
        method = getattr(self, f"_c_{st.kind.lower()}", None)
        if method is None:
            raise FirmwareError(st.pos, f"{st.kind} is not supported")
        tokens = sum(tokens_in(a) for a in st.args) + tokens_in(st.target) + sum(
            tokens_in(i.expr) + tokens_in(i.count) + sum(map(tokens_in, i.waits)) +
            (len(i.text) if i.kind == "text" else 0)  # a string is a token per character
            for i in st.items) + sum(tokens_in(v) for v, _ in st.targets)
        # A generated GOTO (ELSE, CASE) is the tokenizer's jump token: it costs a GOTO.
        cost = timing.cost_s("GOTO" if st.generated else st.kind, tokens) * self.scale
        fn: Callable[[float], int] = method(st, k, cost)
        return fn

    def _c_end(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        def end(_: float) -> int:
            self.t += cost
            self.halted = True
            return k
        return end

    def _c_let(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        assert st.target is not None and st.args[0] is not None
        store = self.write_var(st.target)
        value, _ = self._expr(st.args[0])
        nxt = k + 1

        def let(_: float) -> int:
            store(value())
            self.t += cost
            return nxt
        return let

    def _c_goto(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        target = self._label(st, st.labels[0])

        def goto(_: float) -> int:
            self.t += cost
            return target
        return goto

    def _conditional(self, st: Statement, k: int, cost: float, jump_when: bool
                     ) -> Callable[[float], int]:
        assert st.args[0] is not None
        test, _ = self._expr(st.args[0])
        target, nxt, jump = self._label(st, st.labels[0]), k + 1, self._jump_s

        def branch(_: float) -> int:
            self.t += cost
            if bool(test()) == jump_when:
                self.t += jump
                return target
            return nxt
        return branch

    def _c_if(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        return self._conditional(st, k, cost, True)

    def _c_jumpifnot(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        return self._conditional(st, k, cost, False)

    def _c_gosub(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        target, stack, jump = self._label(st, st.labels[0]), self._stack, self._jump_s

        def gosub(_: float) -> int:
            self.t += cost + jump
            stack.append(k + 1)
            del stack[:-GOSUB_DEPTH]
            return target
        return gosub

    def _c_return(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        stack, jump = self._stack, self._jump_s

        def ret(_: float) -> int:
            if not stack:
                raise FirmwareError(st.pos, "RETURN without a GOSUB")
            self.t += cost + jump
            return stack.pop()
        return ret

    def _c_ongoto(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        return self._on(st, k, cost, gosub=False)

    def _c_ongosub(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        return self._on(st, k, cost, gosub=True)

    def _on(self, st: Statement, k: int, cost: float, gosub: bool) -> Callable[[float], int]:
        assert st.args[0] is not None
        index, _ = self._expr(st.args[0])
        targets = [self._label(st, name) for name in st.labels]
        stack, jump = self._stack, self._jump_s

        def on(_: float) -> int:
            self.t += cost
            i = index()
            if i >= len(targets):
                return k + 1
            self.t += jump
            if gosub:
                stack.append(k + 1)
                del stack[:-GOSUB_DEPTH]
            return targets[i]
        return on

    def _c_for(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        assert st.target is not None and st.args[0] is not None and st.args[1] is not None
        store = self.write_var(st.target)
        start, _ = self._expr(st.args[0])
        end, _ = self._expr(st.args[1])
        loop = int(st.extra["id"])  # type: ignore[call-overload]
        down = self._for_down

        def for_(_: float) -> int:
            first = start()
            store(first)
            down[loop] = first > end()
            self.t += cost
            return k + 1
        return for_

    def _c_next(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        assert st.target is not None and st.args[1] is not None and st.args[2] is not None
        load, store = self.read_var(st.target), self.write_var(st.target)
        end, _ = self._expr(st.args[1])
        step, _ = self._expr(st.args[2])
        loop = int(st.extra["id"])  # type: ignore[call-overload]
        body, down, jump = self._label(st, st.labels[0]), self._for_down, self._jump_s

        def next_(_: float) -> int:
            self.t += cost
            value, limit = load(), end()
            new = value - step() if down[loop] else value + step()
            if not 0 <= new <= MASK:
                return k + 1
            store(new)
            again = load()
            if (again >= limit) if down[loop] else (again <= limit):
                self.t += jump
                return body
            return k + 1
        return next_

    def _pin_op(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        pin = self._pin(st.args[0])
        effects = PIN_EFFECTS[st.kind]

        def pin_command(_: float) -> int:
            p = pin() & 15
            for reg, value in effects:
                self._set(reg, p, value)
            self.t += cost
            return k + 1
        return pin_command

    _c_high = _c_low = _c_toggle = _c_input = _c_output = _c_reverse = _pin_op

    def _set(self, reg: int, bit: int, value: int | None) -> None:
        """Set (1), clear (0) or flip (None) `bit` of OUTS (reg 2) or DIRS (reg 4)."""
        i = reg + (bit >> 3)
        m = 1 << (bit & 7)
        self.mem[i] = self.mem[i] ^ m if value is None else (
            self.mem[i] | m if value else self.mem[i] & ~m & 0xFF)

    def _c_pulsout(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        pin = self._pin(st.args[0])
        width, _ = self._expr(st.args[1])  # type: ignore[arg-type]
        unit = timing.PULSE_UNIT_S

        def pulsout(_: float) -> int:
            p, units = pin() & 15, width()
            self._set(4, p, 1)
            self.t += cost
            if self.on_pulse is not None:
                self.on_pulse(self.t, p, units)
            self.t += units * unit
            return k + 1
        return pulsout

    def _c_pause(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        ms, _ = self._expr(st.args[0])  # type: ignore[arg-type]

        def pause(_: float) -> int:
            self.t += cost + ms() * 1e-3
            return k + 1
        return pause

    def _c_freqout(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        self._pin(st.args[0])
        ms, _ = self._expr(st.args[1])  # type: ignore[arg-type]

        def freqout(_: float) -> int:
            self.t += cost + ms() * 1e-3
            return k + 1
        return freqout

    def _c_read(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        address, _ = self._expr(st.args[0])  # type: ignore[arg-type]
        stores = [(self.write_var(v), word) for v, word in st.targets]
        rom = self.eeprom

        def read(_: float) -> int:
            at = address()
            for store, word in stores:
                if word:
                    store(rom[at & 0x7FF] | rom[(at + 1) & 0x7FF] << 8)
                    at += 2
                else:
                    store(rom[at & 0x7FF])
                    at += 1
            self.t += cost
            return k + 1
        return read

    def _c_write(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        address, _ = self._expr(st.args[0])  # type: ignore[arg-type]
        values = [self._expr(v)[0] for v in st.args[1:]]  # type: ignore[arg-type]
        rom, per_byte, wear = self.eeprom, timing.EEPROM_WRITE_S, self.eeprom_writes

        def write(_: float) -> int:
            at = address()
            n = 0
            for value, word in zip(values, st.word, strict=True):
                v = value()
                for b in (v & 0xFF, v >> 8 & 0xFF)[:2 if word else 1]:
                    rom[at & 0x7FF] = b
                    wear[at & 0x7FF] = wear.get(at & 0x7FF, 0) + 1
                    at += 1
                    n += 1
            self.t += cost + n * per_byte
            return k + 1
        return write

    def _c_lookup(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        index, _ = self._expr(st.args[0])  # type: ignore[arg-type]
        values = [self._expr(v)[0] for v in st.args[1:]]  # type: ignore[arg-type]
        store = self.write_var(st.target)  # type: ignore[arg-type]

        def lookup(_: float) -> int:
            i = index()
            if i < len(values):
                store(values[i]())
            self.t += cost
            return k + 1
        return lookup

    def _c_lookdown(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        value, _ = self._expr(st.args[0])  # type: ignore[arg-type]
        values = [self._expr(v)[0] for v in st.args[1:]]  # type: ignore[arg-type]
        store = self.write_var(st.target)  # type: ignore[arg-type]
        test = COMPARE[str(st.extra["op"])]

        def lookdown(_: float) -> int:
            v = value()
            for i, item in enumerate(values):
                if test(v, item()):
                    store(i)
                    break
            self.t += cost
            return k + 1
        return lookdown

    # ---- serial -----------------------------------------------------------------------

    def _baud(self, st: Statement) -> Value:
        fn, mode = self._expr(st.args[1])  # type: ignore[arg-type]
        if mode is not None and timing.baudmode_rate(mode) > 50_000:
            raise FirmwareError(st.args[1].pos, f"baudmode {mode}: above the BS2's 50000 "  # type: ignore[union-attr]
                                               "baud")
        return fn

    def _heard(self, pin: int, mode: int, pins: tuple[int, ...]) -> bool:
        """Whether a byte at baudmode `mode` on `pin` is framed by the host's line."""
        if pin not in pins:
            return False
        rate = timing.baudmode_rate(mode)
        inverted = bool(mode & 0x4000) and pin != 16  # pin 16's polarity is fixed in hardware
        return abs(rate - self.line_baud) <= BAUD_TOLERANCE * self.line_baud and \
            not inverted and not mode & 0x2000

    def _send(self, when: float, b: int) -> None:
        heapq.heappush(self.output, (when, self._order, b))
        self._order += 1
        if self.on_output is not None:
            self.on_output(when, b)

    def _formatted(self, item: IOItem) -> Callable[[], bytes]:
        """An output item's bytes: a value, a string, STR var\\n, or DEC/HEX/BIN value."""
        if item.kind == "text":
            data = item.text
            return lambda: data
        if item.kind == "str":
            assert item.expr is not None
            cell, index = self._place(item.expr)
            if index is not None:
                raise FirmwareError(item.pos, "STR takes an array, not one element")
            count = self._expr(item.count)[0] if item.count is not None else (lambda: cell.count)
            base = cell

            def text() -> bytes:
                return bytes(self._reader(Cell(base.offset + j * base.width, base.width),
                                          item.pos)() & 0xFF for j in range(count()))
            return text
        value, _ = self._expr(item.expr)  # type: ignore[arg-type]
        if item.kind == "value":
            return lambda: bytes([value() & 0xFF])
        kind, digits, prefix = item.kind, item.digits, item.prefix
        label = (item.expr.name if isinstance(item.expr, Name) else "?").encode() \
            if item.text == b"?" else b""

        def number() -> bytes:
            v = value()
            signed = kind.startswith("S")
            neg = signed and bool(v & 0x8000)
            mag = -v & MASK if neg else v
            base = kind.lstrip("S")
            fmt = {"DEC": "d", "HEX": "X", "BIN": "b"}[base]
            body = format(mag, fmt)
            if digits:
                body = body.rjust(digits, "0")[-digits:]
            mark = {"HEX": "$", "BIN": "%"}.get(base, "") if prefix else ""
            text = ("-" if neg else "") + mark + body
            if label:
                return label + b" = " + text.encode() + b"\r"
            return text.encode()
        return number

    def _c_serout(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        pin = self._pin(st.args[0], limit=16)
        baud = self._baud(st)
        pace = self._expr(st.args[2])[0] if st.args[2] is not None else (lambda: 0)
        parts = [self._formatted(i) for i in st.items]
        return self._sender(k, cost, pin, baud, pace, parts, capture=False)

    def _c_debug(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        parts = [self._formatted(i) for i in st.items]
        return self._sender(k, cost, lambda: 16, lambda: 84, lambda: 0, parts, capture=True)

    def _sender(self, k: int, cost: float, pin: Value, baud: Value, pace: Value,
                parts: list[Callable[[], bytes]], capture: bool) -> Callable[[float], int]:
        def serout(_: float) -> int:
            p, mode, gap = pin(), baud(), pace() * 1e-3
            data = b"".join(part() for part in parts)
            if capture:
                self.debug += data
            byte_s = timing.byte_time_s(timing.baudmode_rate(mode))
            heard = self._heard(p, mode, self.tx_pins)
            self.t += cost
            for j, b in enumerate(data):
                if j:
                    self.t += gap
                self.t += byte_s
                if heard:
                    self._send(self.t, b)
                elif p in self.tx_pins:
                    self.bytes_unheard += 1
            return k + 1
        return serout

    def _c_serin(self, st: Statement, k: int, cost: float) -> Callable[[float], int]:
        pin = self._pin(st.args[0], limit=16)
        baud = self._baud(st)
        timeout = self._expr(st.args[2])[0] if st.args[2] is not None else None
        on_timeout = self._label(st, st.labels[0]) if st.labels[0] else -1
        if st.labels[1]:
            self._label(st, st.labels[1])  # parity errors cannot happen at 8N1: never taken
        items = [self._input(i) for i in st.items]

        def serin(t: float) -> int:
            s = self._serin
            if s is None:
                self.t += cost
                wait = timeout() * 1e-3 if timeout is not None else float("inf")
                mode, p = baud(), pin()
                s = self._serin = _Serin(self.t, wait,
                                         timing.byte_time_s(timing.baudmode_rate(mode)),
                                         self._heard(p, mode, self.rx_pins))
            rx = self.rx
            byte_s = s.byte_s
            while rx:
                start, b = rx[0]
                if start < s.listen:
                    rx.popleft()
                    self.bytes_lost += 1
                    continue
                if start > s.deadline:
                    break
                rx.popleft()
                if not s.heard:
                    self.bytes_unheard += 1
                    continue
                end = start + byte_s
                s.deadline = end + s.wait
                while s.item < len(items) and items[s.item](s, b, None):
                    s.item += 1  # items that take no byte (STR x\0, SKIP 0)
                if s.item < len(items) and items[s.item](s, b, b):
                    s.item += 1
                    while s.item < len(items) and items[s.item](s, b, None):
                        s.item += 1
                if s.item == len(items):
                    self._serin = None
                    self.t = end
                    return k + 1
            if s.deadline <= t or (rx and rx[0][0] > s.deadline):
                self._serin = None
                self.t = s.deadline + self._jump_s
                assert on_timeout >= 0  # without a timeout the deadline is never reached
                return on_timeout
            return BLOCKED
        return serin

    def _input(self, item: IOItem) -> Callable[[_Serin, int, int | None], bool]:
        """An input item as a matcher: fed each byte (None: "are you done without one?"),
        it returns True when the item is complete."""
        if item.kind == "wait":
            waits = [self._expr(w)[0] for w in item.waits]

            def wait(s: _Serin, _: int, b: int | None) -> bool:
                if b is None:
                    return False
                # A byte that breaks a partial match is tested again as a new start (an
                # unverified assumption about the BS2's WAIT; see docs/firmware.md).
                if (b == waits[s.matched]() & 0xFF):
                    s.matched += 1
                else:
                    s.matched = 1 if b == waits[0]() & 0xFF else 0
                if s.matched == len(waits):
                    s.matched = 0
                    return True
                return False
            return wait
        if item.kind in ("str", "skip"):
            count_fn = self._expr(item.count)[0]  # type: ignore[arg-type]
            store_at: Callable[[int, int], None] | None = None
            if item.kind == "str":
                assert item.expr is not None
                cell, index = self._place(item.expr)
                if index is not None:
                    raise FirmwareError(item.pos, "STR takes an array, not one element")

                # STR may run past the array into the variables after it, as on a Stamp.
                room = (8 * RAM_BYTES - cell.offset) // cell.width
                writers = [self._writer(Cell(cell.offset + j * cell.width, cell.width),
                                        item.pos) for j in range(room)]

                def store_at(j: int, v: int) -> None:
                    if j >= len(writers):
                        raise FirmwareError(item.pos, "STR runs past the end of RAM")
                    writers[j](v)
                if isinstance(item.count, Num) and item.count.value > cell.count:
                    raise FirmwareError(item.pos, f"STR {getattr(item.expr, 'name', '')}\\"
                                        f"{item.count.value}: the array has {cell.count}")

            def take(s: _Serin, _: int, b: int | None) -> bool:
                if s.count < 0:
                    s.count = count_fn()
                    s.taken = 0
                if s.count == 0:
                    s.count = -1
                    return True
                if b is None:
                    return False
                if store_at is not None:
                    store_at(s.taken, b)
                s.taken += 1
                s.count -= 1
                if s.count == 0:
                    s.count = -1
                    return True
                return False
            return take
        assert item.expr is not None
        store = self.write_var(item.expr)
        if item.kind == "value":
            def one(s: _Serin, _: int, b: int | None) -> bool:
                if b is None:
                    return False
                store(b)
                return True
            return one
        radix = {"DEC": 10, "HEX": 16, "BIN": 2}[item.kind]
        digits = "0123456789ABCDEF"[:radix]

        def number(s: _Serin, _: int, b: int | None) -> bool:
            if b is None:
                return False
            c = chr(b).upper()
            if c in digits:
                s.number = (max(s.number, 0) * radix + digits.index(c)) & MASK
                return False
            if s.number < 0:
                return False  # not started: skip what is not a digit
            store(s.number)
            s.number = -1
            return True
        return number
