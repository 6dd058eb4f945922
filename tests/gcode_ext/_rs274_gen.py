"""Random LinuxCNC lathe programs for the differential harness against ``rs274 -g``.

:func:`program` builds one program from a seed, statement by statement, from a small grammar of
what lathe programs contain: straight moves and arcs (I/K and R, valid ones built on the
circle through the tool's position, some deliberately wrong), parameter assignments with
random expressions (every operator and function of RS274NGC, numbered, local and global named
parameters), o-word control flow (if/elseif/else, while, do-while, repeat, subroutines with
arguments and return values), G7/G8, G20/G21, G90/G91, G93/G94/G95 feeds, G96 D S / G97 S,
spindle and coolant M-codes, dwells, threads (G33), drilling cycles in G17 (which rs274
expands into moves), messages, and now and then a fault (an unknown code, two codes of one
modal group, a word twice, an arc that does not close, a division by zero, an undefined
parameter, a line longer than rs274 reads ...).

Every line carries its line number as an N word, so that rs274's canonical calls and its error
report name the line they come from.

Examples
--------
>>> text = program(7)
>>> text.splitlines()[0].startswith("N1 ")
True
>>> program(7) == text
True
"""

from __future__ import annotations

import random

__all__ = ["program", "PROGRAM_COUNT_CI"]

# Programs run by the test suite (the bench script runs as many as asked, 10,000 by default).
PROGRAM_COUNT_CI = 150

_FUNCS = ("sin", "cos", "tan", "abs", "fix", "fup", "round", "exp")
_SAFE_DOMAIN = {"asin": "[{} / [abs[{}] + 1]]", "acos": "[{} / [abs[{}] + 1]]",
                "sqrt": "abs[{}]", "ln": "[abs[{}] + 1]"}
_CMP = ("eq", "ne", "gt", "ge", "lt", "le")
_LOGIC = ("and", "or", "xor")


class _Gen:
    def __init__(self, seed: int):
        self.r = random.Random(seed)
        self.lines: list[str] = []
        self.units = "G21"
        self.diameter = False
        self.incremental = False
        self.pos: tuple[float, float] | None = (0.0, 0.0)   # (x radius, z), program units
        self.feed_set = False
        self.inverse_time = False
        self.spindle_on = False
        self.known: dict[int, float] = {}
        self.named: list[str] = []
        self.subs: list[tuple[str, int]] = []
        self.label = 100
        self.depth = 0

    # ------------------------------------------------------------------ output
    def emit(self, text: str) -> None:
        self.lines.append(text)

    def text(self) -> str:
        return "".join(f"N{i} {ln}\n" if ln else "\n" for i, ln in enumerate(self.lines, 1))

    def num(self, v: float) -> str:
        return f"{v:.4f}".rstrip("0").rstrip(".") if self.r.random() < 0.8 else f"{v:.3f}"

    # ------------------------------------------------------------------ expressions
    def expr(self, depth: int = 0) -> str:
        r = self.r
        k = r.random()
        if depth > 2 or k < 0.3:
            return self.atom()
        if k < 0.55:
            op = r.choice(("+", "-", "*", "/", "mod", "**", "+", "-", "*"))
            a, b = self.expr(depth + 1), self.expr(depth + 1)
            if op in ("/", "mod"):
                b = f"[abs[{b}] + 1]"
            if op == "**":
                a, b = f"abs[{a}]", str(r.randint(0, 3))
            return f"[{a} {op} {b}]"
        if k < 0.7:
            return f"{r.choice(_FUNCS)}[{self.expr(depth + 1)}]"
        if k < 0.8:
            name = r.choice(tuple(_SAFE_DOMAIN))
            inner = self.expr(depth + 1)
            return f"{name}[{_SAFE_DOMAIN[name].format(inner, inner)}]"
        if k < 0.87:
            return f"atan[{self.expr(depth + 1)}]/[{self.expr(depth + 1)}]"
        if k < 0.95:
            return f"[{self.expr(depth + 1)} {r.choice(_CMP)} {self.expr(depth + 1)}]"
        return f"[{self.expr(depth + 1)} {r.choice(_LOGIC)} {self.expr(depth + 1)}]"

    def atom(self) -> str:
        r = self.r
        k = r.random()
        if k < 0.45 or not (self.known or self.named):
            return self.num(r.uniform(-5, 5))
        if k < 0.75 and self.known:
            return f"#{r.choice(sorted(self.known))}"
        if k < 0.85 and self.named:
            return f"#<{r.choice(self.named)}>"
        if k < 0.9:
            return f"#{r.randint(31, 60)}"           # never set: reads 0
        return r.choice(("#<_x>", "#<_z>", "#5420", "#5422", "#<_metric>", "#<_feed>",
                         "#<_rpm>", "#<_lathe_diameter_mode>", "#<_motion_mode>",
                         "#<_call_level>", "#5400", "#5220", "#5221", "#<_absolute>"))

    def cond(self) -> str:
        return f"[{self.expr(1)} {self.r.choice(_CMP)} {self.expr(1)}]"

    # ------------------------------------------------------------------ coordinates
    def xword(self, x_radius: float) -> str:
        v = x_radius * (2 if self.diameter else 1)
        return self.value(v)

    def value(self, v: float) -> str:
        r = self.r
        k = r.random()
        if k < 0.75 or not self.known:
            return self.num(v)
        n = r.choice(sorted(self.known))
        return f"[#{n} + {self.num(v - self.known[n])}]"

    def target(self) -> tuple[float, float]:
        r = self.r
        return (round(r.uniform(0.5, 30.0), 3), round(r.uniform(-40.0, 5.0), 3))

    def words_to(self, x: float, z: float, letters: str = "XZ") -> str:
        """Axis words that take the tool from self.pos to (x, z) in the present modes."""
        if self.incremental:
            assert self.pos is not None
            dx, dz = x - self.pos[0], z - self.pos[1]
            out = []
            if "X" in letters:
                out.append("X" + self.num(dx * (2 if self.diameter else 1)))
            if "Z" in letters:
                out.append("Z" + self.num(dz))
            return " ".join(out)
        out = []
        if "X" in letters:
            out.append("X" + self.xword(x))
        if "Z" in letters:
            out.append("Z" + self.value(z))
        return " ".join(out)

    # ------------------------------------------------------------------ statements
    def feed_words(self) -> str:
        if self.inverse_time:
            return f" F{self.num(self.r.uniform(50, 500))}"
        if not self.feed_set or self.r.random() < 0.1:
            self.feed_set = True
            return f" F{self.num(self.r.uniform(20, 400))}"
        return ""

    def straight(self) -> None:
        r = self.r
        if self.pos is None:
            self.incremental_off()
        x, z = self.target()
        letters = r.choice(("XZ", "XZ", "X", "Z"))
        nx = x if "X" in letters else self.pos[0]
        nz = z if "Z" in letters else self.pos[1]
        words = self.words_to(nx, nz, letters)
        if r.random() < 0.35:
            self.emit(f"G0 {words}")
        else:
            self.emit(f"G1 {words}{self.feed_words()}")
        self.pos = (nx, nz)

    def incremental_off(self) -> None:
        if self.incremental:
            self.emit("G90")
            self.incremental = False
        x, z = self.target()
        self.emit(f"G0 X{self.xword(x)} Z{self.num(z)}")
        self.pos = (x, z)

    def arc(self) -> None:
        import math
        r = self.r
        if self.pos is None:
            self.incremental_off()
        x0, z0 = self.pos
        radius = r.uniform(0.5, 6.0)
        a0 = r.uniform(0, 2 * math.pi)
        cx, cz = x0 - radius * math.cos(a0), z0 - radius * math.sin(a0)
        a1 = a0 + r.uniform(-2.5, 2.5)
        x1, z1 = cx + radius * math.cos(a1), cz + radius * math.sin(a1)
        code = r.choice(("G2", "G3"))
        x1, z1 = round(x1, 4), round(z1, 4)
        words = self.words_to(x1, z1)
        k = r.random()
        if k < 0.55:
            centre = f"I{self.num(cx - x0)} K{self.num(cz - z0)}"
        elif k < 0.9:
            # R: the sign picks the arc through the centre's side; a wrong sign is still an arc.
            centre = f"R{self.num(radius * r.choice((1, 1, -1)))}"
        else:
            centre = f"I{self.num(r.uniform(-3, 3))} K{self.num(r.uniform(-3, 3))}"  # likely bad
        turns = f" P{r.randint(1, 2)}" if r.random() < 0.05 else ""
        self.emit(f"{code} {words} {centre}{turns}{self.feed_words()}")
        self.pos = None if turns or k >= 0.9 or k >= 0.55 else (x1, z1)
        if k >= 0.55 and k < 0.9:
            self.pos = None  # which end the R arc reaches is rs274's business; re-sync after

    def assign(self) -> None:
        r = self.r
        k = r.random()
        if k < 0.5:
            # #20-#29 are the loops' counters: never assigned elsewhere (no runaway loops).
            n = r.randint(1, 19) if r.random() < 0.5 else r.randint(100, 200)
            if r.random() < 0.5:
                v = round(r.uniform(-10, 10), 3)
                self.emit(f"#{n} = {self.num(v)}")
                self.known[n] = float(self.num(v))
            else:
                self.emit(f"#{n} = {self.expr()}")
                self.known.pop(n, None)
        else:
            name = r.choice(("a", "len", "_g", "_depth", "b2"))
            self.emit(f"#<{name}> = {self.expr()}")
            if name not in self.named:
                self.named.append(name)

    def modal(self) -> None:
        r = self.r
        k = r.random()
        if k < 0.15:
            self.diameter = not self.diameter
            self.emit("G7" if self.diameter else "G8")
        elif k < 0.25:
            old = self.units
            self.units = "G20" if old == "G21" else "G21"
            self.emit(self.units)
            f = 1 / 25.4 if self.units == "G20" else 25.4
            if self.pos is not None:
                self.pos = (self.pos[0] * f, self.pos[1] * f)
            self.known = {}
        elif k < 0.35:
            if self.pos is not None:
                self.incremental = not self.incremental
                self.emit("G91" if self.incremental else "G90")
        elif k < 0.5:
            mode = r.choice(("G94", "G95", "G94", "G93"))
            self.inverse_time = mode == "G93"
            self.feed_set = False
            f = r.uniform(0.05, 0.3) if mode == "G95" else r.uniform(20, 400)
            if mode == "G93":
                self.emit("G93")
            else:
                self.emit(f"{mode} F{self.num(f)}")
                self.feed_set = True
        elif k < 0.65:
            if r.random() < 0.5:
                self.emit(f"G96 D{r.randint(500, 3000)} S{r.randint(50, 250)} "
                          f"{r.choice(('M3', 'M4'))}")
            else:
                self.emit(f"G97 S{r.randint(100, 2500)} {r.choice(('M3', 'M4'))}")
            self.spindle_on = True
        elif k < 0.72:
            self.emit(r.choice(("M5", "M7", "M8", "M9", "M9")))
        elif k < 0.8:
            self.emit(f"G4 P{self.num(r.uniform(0, 2))}")
        elif k < 0.83:
            self.emit(r.choice(("(plain comment)", "(MSG, hello)", f"(DEBUG, x=#<_x> #1)",
                                "; tail comment", "G64 P0.01", "G61", "G40", "G49", "G54",
                                "G17", "G18", "G18")))
        elif k < 0.86:
            # Work offsets, kept in the parameters: later moves depend on them.
            self.emit(r.choice((f"G10 L2 P1 X{self.num(r.uniform(-3, 3))} Z{self.num(r.uniform(-3, 3))}",
                                f"G10 L20 P2 X{self.num(r.uniform(0, 5))} Z{self.num(r.uniform(-5, 0))}",
                                "G55", "G54", f"G92 X{self.num(r.uniform(0, 20))} Z0", "G92.1",
                                "G92.2", "G92.3", "G28.1", f"#5221 = {self.num(r.uniform(-1, 1))}",
                                "G28", "G30")))
            self.pos = None
        elif k < 0.92 and self.spindle_on and self.pos is not None and not self.incremental:
            self.thread()
        else:
            self.drill()

    def thread(self) -> None:
        r = self.r
        x, z = self.pos
        self.emit(f"G33 Z{self.num(z - r.uniform(2, 10))} K{self.num(r.uniform(0.5, 2))}")
        self.pos = None

    def drill(self) -> None:
        r = self.r
        code = r.choice(("G81", "G82", "G83", "G73", "G85", "G89", "G86"))
        words = f"X0 Z{self.num(-r.uniform(2, 10))} R{self.num(r.uniform(0.5, 3))}"
        if code in ("G82", "G89", "G86"):
            words += f" P{self.num(r.uniform(0, 1))}"
        if code in ("G83", "G73"):
            words += f" Q{self.num(r.uniform(0.5, 3))}"
        ret = r.choice(("G98", "G99"))
        self.emit("G17")
        self.emit(f"{ret} {code} {words}{self.feed_words()}")
        if r.random() < 0.4:
            self.emit(f"Z{self.num(-r.uniform(2, 10))}")  # repeated with the cycle in force
        self.emit("G80")
        self.emit("G18")
        self.pos = None

    def fault(self) -> None:
        r = self.r
        faults = ["G1 G0 X1", "M7 M8", "M3 M4", "G123 X1", "M1500", "M120", "G1 X1 X2",
                  "G2 X1 Z1", "#1 = [1 / 0]", "#2 = sqrt[-1]", "G0 X#<undefined_name>",
                  "G0 Y1", "G1 X1.2.3", "G0 X[1 + ]", "o999 endwhile", "G4",
                  "G0 X[2 +] Z1", "#5602 = 1", "G10 L2 P10 X1", "G0 X" + "1" * 260,
                  "G33 Z-1", "G96 S100", "G0 X1 (unclosed", "G1 X5 F-1", "M6 T1.5",
                  "G0 X1 @1", "G0 X acos[2]", "G2 X1 Z1 R0.1"]
        self.emit(r.choice(faults))

    def block_of(self, n: int) -> None:
        for _ in range(n):
            self.statement()

    def control(self) -> None:
        r = self.r
        self.label += 1
        o = self.label
        self.depth += 1
        k = r.random()
        if k < 0.35:
            self.emit(f"o{o} if {self.cond()}")
            self.block_of(r.randint(1, 3))
            if r.random() < 0.4:
                self.emit(f"o{o} elseif {self.cond()}")
                self.block_of(r.randint(1, 2))
            if r.random() < 0.5:
                self.emit(f"o{o} else")
                self.block_of(r.randint(1, 2))
            self.emit(f"o{o} endif")
        elif k < 0.6:
            c = r.randint(20, 29)
            self.emit(f"#{c} = 0")
            self.emit(f"o{o} while [#{c} lt {r.randint(0, 4)}]")
            self.emit(f"#{c} = [#{c} + 1]")
            self.block_of(r.randint(1, 3))
            if r.random() < 0.3:
                self.emit(f"o{o + 5000} if [#{c} eq 2]")
                self.emit(f"o{o} {r.choice(('break', 'continue'))}")
                self.emit(f"o{o + 5000} endif")
                self.block_of(1)
            self.emit(f"o{o} endwhile")
            self.known.pop(c, None)
        elif k < 0.75:
            c = r.randint(20, 29)
            self.emit(f"#{c} = 0")
            self.emit(f"o{o} do")
            self.block_of(r.randint(1, 2))
            self.emit(f"#{c} = [#{c} + 1]")
            self.emit(f"o{o} while [#{c} lt {r.randint(1, 3)}]")
            self.known.pop(c, None)
        elif k < 0.9:
            self.emit(f"o{o} repeat [{r.randint(0, 3)}]")
            self.block_of(r.randint(1, 2))
            self.emit(f"o{o} endrepeat")
        elif self.subs:
            name, nargs = r.choice(self.subs)
            args = " ".join(f"[{self.expr(1)}]" for _ in range(nargs))
            self.emit(f"o<{name}> call {args}")
            if r.random() < 0.5:
                self.emit("#<ret> = #<_value>")
                if "ret" not in self.named:
                    self.named.append("ret")
        self.depth -= 1
        self.pos = None

    def statement(self) -> None:
        r = self.r
        k = r.random()
        if k < 0.3:
            self.straight()
        elif k < 0.45:
            self.arc()
        elif k < 0.6:
            self.assign()
        elif k < 0.82:
            self.modal()
        elif k < 0.97 and self.depth < 2:
            self.control()
        elif r.random() < 0.5:
            self.fault()
        else:
            self.straight()

    def subroutine(self, name: str) -> None:
        r = self.r
        nargs = r.randint(0, 3)
        self.emit(f"o<{name}> sub")
        saved = dict(self.known), self.pos, self.depth
        self.known = {}
        self.depth = 2
        self.pos = None
        for _ in range(r.randint(1, 3)):
            self.statement()
        if r.random() < 0.3:
            self.emit(f"o<{name}> return [{self.expr(1)}]")
        self.emit(f"o<{name}> endsub")
        self.known, self.pos, self.depth = saved
        self.subs.append((name, nargs))


def program(seed: int, statements: int | None = None) -> str:
    """One random program (text, LinuxCNC dialect, every line numbered ``N<line>``).

    Parameters
    ----------
    seed : int
        The same seed gives the same program.
    statements : int, optional
        Statements in the main program (default: 8 to 30, from the seed).

    Returns
    -------
    str
    """
    g = _Gen(seed)
    r = g.r
    g.emit(f"G18 {r.choice(('G21', 'G21', 'G20'))} G90 G94 G40 {r.choice(('G8', 'G7'))}")
    g.units = g.lines[-1].split()[1]
    g.diameter = g.lines[-1].endswith("G7")
    for i in range(r.randint(0, 2)):
        g.subroutine(f"s{i}")
    g.emit(f"G0 X{g.xword(20.0)} Z5")
    g.pos = (20.0, 5.0)
    for _ in range(statements if statements is not None else r.randint(8, 30)):
        g.statement()
    g.emit("M5 M9" if r.random() < 0.5 else "M5")
    g.emit("M2")
    return g.text()
