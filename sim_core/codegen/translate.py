"""Translate the kernel's jitted law functions (a restricted Python subset) into C99.

The subset is what ``sim_core/controllers/*.py``, ``actuator.py``, ``model/class_one.py`` and
the system modules' ``sigma_of``/``torque_of`` use: float arithmetic (``**`` included),
``math.*``, ``abs``/``min``/``max``, indexing of the flat arrays ``p`` (parameters), ``c``
(controller state), ``m`` (measurement) and ``d`` (diagnostics) by integer constants
(``layout`` slots, a module's ``G_*``/``C_*`` offsets, locals bound to them), constant slices
of ``p`` (``pm = p[A:B]``: a view whose element i is slot A + i, passable to a helper),
``if``/``elif``/``else``, local variables, tuple assignment, ``return`` of a value or a tuple,
and calls of other jitted helpers (translated in turn). Slots fixed for a build
(:attr:`Translation.fixed`, e.g. ``P_SYSTEM``) are constants: an ``if`` on them keeps only its
taken branch. Anything else raises :class:`CodegenError` naming the line: the export never
silently drops a construct.
"""

from __future__ import annotations

import ast
import inspect
import math
import operator
import textwrap
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_core.engine import layout as Lo


class CodegenError(Exception):
    """A construct of a law function that the C generator does not translate."""


C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "tau volt sat cmd".split()
)
# Array parameters by convention: name -> (C declaration, how an element is addressed).
ARRAY_PARAMS = {
    "p": "const iwip_gains *p",
    "c": "iwip_state *c",
    "m": "const iwip_real *m",
    "d": "iwip_diag *d",
}
MATH_FUNCS = ("sqrt", "sin", "cos", "tan", "atan", "atan2", "tanh", "exp", "log", "floor", "fabs")
D_NAMES = {v: k[2:].lower() for k, v in vars(Lo).items() if k.startswith("D_") and isinstance(v, int)}
P_NAMES = {v: k[2:].lower() for k, v in vars(Lo).items() if k.startswith("P_") and isinstance(v, int) and v < Lo.P_C0}


@dataclass
class Naming:
    """Field names of the gains (p slots) and state (c slots) structs, from the law module."""

    gains: dict[int, str]  # absolute p slot >= P_C0 -> name
    state: dict[int, str]  # c slot -> name

    @classmethod
    def of_module(cls, module: types.ModuleType) -> Naming:
        """``G_X = i`` names gain slot ``P_C0 + i`` ``x``; ``C_X = j`` names state slot j ``x``."""
        gains: dict[int, str] = {}
        state: dict[int, str] = {}
        for key, value in vars(module).items():
            if isinstance(value, int) and not isinstance(value, bool):
                if key.startswith("G_"):
                    gains[Lo.P_C0 + value] = key[2:].lower()
                elif key.startswith("C_"):
                    state[value] = key[2:].lower()
        return cls(gains, state)


@dataclass(frozen=True)
class View:
    """A view of the parameter array ``p``: its element i is slot ``offset + i`` (``length``: None, unchecked)."""

    offset: int
    length: int | None


@dataclass
class CFunction:
    """One translated function: its C name, signature and body."""

    py_name: str
    c_name: str
    params: list[str]  # Python parameter names
    n_returns: int  # 0 void, 1 scalar, >1 tuple (out pointers)
    text: str


@dataclass
class Translation:
    """Every function translated so far (dependencies first) and the slots they touch."""

    real: str = "double"
    naming: Naming = field(default_factory=lambda: Naming({}, {}))
    functions: dict[str, CFunction] = field(default_factory=dict)
    p_slots: set[int] = field(default_factory=set)
    c_slots: set[int] = field(default_factory=set)
    helpers: set[str] = field(default_factory=set)  # "min", "max": C helpers the code needs
    fixed: dict[int, float] = field(default_factory=dict)  # p slots that are constants of this build

    def gain_name(self, slot: int) -> str:
        """Field of ``iwip_gains`` holding parameter slot ``slot``."""
        if slot in P_NAMES:
            return P_NAMES[slot]
        if slot in self.naming.gains:
            return self.naming.gains[slot]
        raise CodegenError(f"parameter slot {slot} has no name (add a G_ constant to the law module)")

    def state_name(self, slot: int) -> str:
        """Field of ``iwip_state`` holding controller-state slot ``slot``."""
        if slot not in self.naming.state:
            raise CodegenError(f"controller state slot {slot} has no name (add a C_ constant to the law module)")
        return self.naming.state[slot]

    def literal(self, value: float) -> str:
        """A real literal that reads back as exactly ``value`` (rounded to float with --real float)."""
        value = float(value)
        if math.isnan(value):
            return "NAN"
        if math.isinf(value):
            return "INFINITY" if value > 0 else "(-INFINITY)"
        if self.real == "float":
            text = repr(float(np.float32(value)))  # the float's exact value, read back exactly
            return f"{text}f" if value >= 0 else f"({text}f)"
        text = repr(value)
        return text if value >= 0 else f"({text})"

    def math_func(self, name: str) -> str:
        """C name of ``math.name`` for the real type."""
        return name + ("f" if self.real == "float" else "")

    def translate(
        self,
        fn: Any,
        source: str | None = None,
        env: dict[str, Any] | None = None,
        views: Mapping[str, View] | None = None,
    ) -> CFunction:
        """Translate jitted (or plain) function ``fn``; ``source``/``env`` override its code and globals;
        ``views`` binds parameters to views of ``p`` (default: a parameter named ``p`` is ``p``)."""
        py = getattr(fn, "py_func", fn)
        bound = {k: v for k, v in (views or {}).items() if v != View(0, None)}
        key = f"{py.__module__}.{py.__name__}" + "".join(f"[{k}@{v.offset}]" for k, v in sorted(bound.items()))
        if key in self.functions:
            return self.functions[key]
        if source is None:
            source = textwrap.dedent(inspect.getsource(py))
        tree = ast.parse(source)
        defs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == py.__name__]
        if not defs:
            raise CodegenError(f"{key}: no definition of {py.__name__} in its source")
        module_name = py.__module__.rsplit(".", 1)[-1]
        c_name = f"iwip_{module_name}_{py.__name__}"
        taken = {f.c_name for f in self.functions.values()}
        c_name += "".join(f"_{k}{v.offset}" for k, v in sorted(bound.items())) if c_name in taken else ""
        fn_tr = _FunctionTranslator(self, defs[0], env if env is not None else py.__globals__, key, views)
        cfn = fn_tr.run(c_name)
        self.functions[key] = cfn
        return cfn

    def source(self) -> str:
        """The C helpers needed plus every translated function's C text, dependencies first."""
        pre = [
            f"static iwip_real iwip_{name}_(iwip_real a, iwip_real b) {{ return (b {op} a) ? b : a; }}\n"
            for name, op in (("min", "<"), ("max", ">"))
            if name in self.helpers
        ]
        return "\n".join([*pre, *(f.text for f in self.functions.values())])


def _c_ident(name: str) -> str:
    return name + "_" if name in C_KEYWORDS else name


class _FunctionTranslator:
    def __init__(
        self, tr: Translation, node: ast.FunctionDef, env: dict[str, Any], key: str, views: Mapping[str, View] | None
    ) -> None:
        self.tr = tr
        self.node = node
        self.env = env
        self.key = key
        self.params = [a.arg for a in node.args.args]
        # views of p by Python name: (the C pointer that addresses it, the view)
        bound = {"p": View(0, None)} if "p" in self.params else {}
        bound.update(views or {})
        self.views: dict[str, tuple[str, View]] = {k: (k, v) for k, v in bound.items()}
        self.consts: dict[str, int] = {}
        self.locals: list[str] = []
        self.used: set[str] = set()
        self.n_returns: int | None = None
        self.ended = False  # the last block translated ended in a return
        # names bound once only may be folded to integer constants (slot offsets)
        counts: dict[str, int] = {}
        for sub in ast.walk(node):
            if isinstance(sub, (ast.Assign, ast.AugAssign)):
                for tgt in sub.targets if isinstance(sub, ast.Assign) else [sub.target]:
                    for name in ast.walk(tgt):
                        if isinstance(name, ast.Name):
                            counts[name.id] = counts.get(name.id, 0) + 1
        self.single = {n for n, k in counts.items() if k == 1}

    # ------------------------------------------------------------------ helpers
    def fail(self, node: ast.AST, what: str) -> CodegenError:
        line = getattr(node, "lineno", "?")
        return CodegenError(f"{self.key} (line {line} of its source): {what}: {ast.unparse(node)!r}")

    def resolve(self, node: ast.expr) -> Any:
        """The Python object a Name/Attribute chain refers to in the function's globals."""
        if isinstance(node, ast.Name):
            if node.id in self.env:
                return self.env[node.id]
            import builtins

            if hasattr(builtins, node.id):
                return getattr(builtins, node.id)
            raise self.fail(node, "unknown name")
        if isinstance(node, ast.Attribute):
            return getattr(self.resolve(node.value), node.attr)
        raise self.fail(node, "not a name")

    def global_value(self, node: ast.Name | ast.Attribute) -> Any:
        """The object a global name or attribute chain refers to, or None if it names none."""
        try:
            return self.resolve(node)
        except (CodegenError, AttributeError):
            return None

    def const_int(self, node: ast.expr) -> int | None:
        """Value of an integer constant expression (slots, offsets, their sums), else None."""
        if isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.Name):
            if node.id in self.consts:
                return self.consts[node.id]
            if node.id in self.params or node.id in self.locals:
                return None
        if isinstance(node, (ast.Name, ast.Attribute)):
            value = self.global_value(node)
            return value if isinstance(value, int) and not isinstance(value, bool) else None
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
            a, b = self.const_int(node.left), self.const_int(node.right)
            if a is None or b is None:
                return None
            return a + b if isinstance(node.op, ast.Add) else a - b
        return None

    # ------------------------------------------------------------------ expressions
    def p_slot(self, node: ast.Subscript) -> tuple[str, int] | None:
        """(C pointer, absolute slot) of an element of a view of ``p``; None if not one."""
        if not isinstance(node.value, ast.Name) or node.value.id not in self.views:
            return None
        idx = self.const_int(node.slice)
        if idx is None:
            raise self.fail(node, "index is not a constant slot")
        pointer, view = self.views[node.value.id]
        if idx < 0 or (view.length is not None and idx >= view.length):
            raise self.fail(node, "index outside the view of p")
        return pointer, view.offset + idx

    def element(self, node: ast.Subscript) -> str:
        slot = self.p_slot(node)
        if slot is not None:
            pointer, p_idx = slot
            self.used.add(pointer)
            if p_idx in self.tr.fixed:
                return self.tr.literal(self.tr.fixed[p_idx])
            self.tr.p_slots.add(p_idx)
            return f"{pointer}->{self.tr.gain_name(p_idx)}"
        if not isinstance(node.value, ast.Name) or node.value.id not in ARRAY_PARAMS:
            raise self.fail(node, "indexing is only supported on the arrays p, c, m, d")
        if node.value.id not in self.params:
            raise self.fail(node, "array is not a parameter of this function")
        idx = self.const_int(node.slice)
        if idx is None:
            raise self.fail(node, "index is not a constant slot")
        arr = node.value.id
        self.used.add(arr)
        if arr == "c":
            self.tr.c_slots.add(idx)
            return f"c->{self.tr.state_name(idx)}"
        if arr == "d":
            if idx not in D_NAMES:
                raise self.fail(node, "unknown diagnostics slot")
            return f"d->{D_NAMES[idx]}"
        if not 0 <= idx < 4:
            raise self.fail(node, "measurement index out of range")
        return f"m[{idx}]"

    def expr(self, node: ast.expr) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return "1" if node.value else "0"
            if isinstance(node.value, (int, float)):
                return self.tr.literal(node.value)
            raise self.fail(node, "unsupported constant")
        if isinstance(node, ast.Name):
            if node.id in self.consts:
                return self.tr.literal(self.consts[node.id])
            if node.id in self.views or (node.id in ARRAY_PARAMS and node.id in self.params):
                raise self.fail(node, "an array is only usable indexed or passed on")
            if node.id in self.params or node.id in self.locals:
                self.used.add(node.id)
                return _c_ident(node.id)
            value = self.resolve(node)
            return self.value_literal(node, value)
        if isinstance(node, ast.Attribute):
            return self.value_literal(node, self.resolve(node))
        if isinstance(node, ast.Subscript):
            return self.element(node)
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                return self.power(node)
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            op = ops.get(type(node.op))
            if op is None:
                raise self.fail(node, "unsupported operator")
            return f"({self.expr(node.left)} {op} {self.expr(node.right)})"
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return f"(-{self.expr(node.operand)})"
            if isinstance(node.op, ast.UAdd):
                return self.expr(node.operand)
            if isinstance(node.op, ast.Not):
                return f"(!{self.expr(node.operand)})"
            raise self.fail(node, "unsupported unary operator")
        if isinstance(node, ast.Compare):
            if len(node.ops) != 1:
                raise self.fail(node, "chained comparison")
            cmp: dict[type, str] = {
                ast.Lt: "<",
                ast.LtE: "<=",
                ast.Gt: ">",
                ast.GtE: ">=",
                ast.Eq: "==",
                ast.NotEq: "!=",
            }
            op = cmp.get(type(node.ops[0]))
            if op is None:
                raise self.fail(node, "unsupported comparison")
            return f"({self.expr(node.left)} {op} {self.expr(node.comparators[0])})"
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.IfExp):
            return f"({self.expr(node.test)} ? {self.expr(node.body)} : {self.expr(node.orelse)})"
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.fail(node, "unsupported expression")

    def power(self, node: ast.BinOp) -> str:
        """``a ** 2`` (an integer 2) as the product numba computes for it; any other power is refused."""
        if self.const_int(node.right) != 2 or any(isinstance(n, ast.Call) for n in ast.walk(node.left)):
            raise self.fail(node, "unsupported operator (of powers, only a call-free base ** 2)")
        base = self.expr(node.left)
        return f"({base} * {base})"

    def value_literal(self, node: ast.expr, value: Any) -> str:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(node, "not a numeric constant")
        return self.tr.literal(value)

    def call(self, node: ast.Call, outs: list[str] | None = None) -> str:
        if node.keywords:
            raise self.fail(node, "keyword arguments")
        target = self.resolve(node.func)
        args = node.args
        if target is abs and len(args) == 1:
            return f"{self.tr.math_func('fabs')}({self.expr(args[0])})"
        if target in (min, max) and len(args) == 2:
            # Python's min/max keep the first argument unless the second is strictly beyond it.
            self.tr.helpers.add(target.__name__)
            return f"iwip_{target.__name__}_({self.expr(args[0])}, {self.expr(args[1])})"
        if target is float and len(args) == 1:
            return self.expr(args[0])
        if getattr(target, "__module__", None) == "math" or target in [getattr(math, n) for n in MATH_FUNCS]:
            name = getattr(target, "__name__", "")
            if name not in MATH_FUNCS:
                raise self.fail(node, "unsupported math function")
            return f"{self.tr.math_func(name)}({', '.join(self.expr(a) for a in args)})"
        if hasattr(target, "py_func"):
            formals = list(inspect.signature(target.py_func).parameters)
            if len(args) != len(formals):
                raise self.fail(node, "wrong number of arguments")
            views = {
                f: self.views[a.id][1]
                for f, a in zip(formals, args, strict=True)
                if isinstance(a, ast.Name) and a.id in self.views
            }
            callee = self.tr.translate(target, views=views)
            if (callee.n_returns > 1) != (outs is not None):
                raise self.fail(node, "a tuple-returning helper must be unpacked into names")
            if outs is not None and len(outs) != callee.n_returns:
                raise self.fail(node, "unpacking into the wrong number of names")
            cargs = []
            for formal, actual in zip(callee.params, args, strict=True):
                if isinstance(actual, ast.Name) and actual.id in self.views:
                    pointer = self.views[actual.id][0]
                    self.used.add(pointer)
                    cargs.append(pointer)
                elif formal in ARRAY_PARAMS:
                    if not (isinstance(actual, ast.Name) and actual.id == formal and formal in self.params):
                        raise self.fail(node, f"array {formal} must be passed on under its own name")
                    self.used.add(formal)
                    cargs.append(formal)
                else:
                    cargs.append(self.expr(actual))
            cargs += [f"&{_c_ident(o)}" for o in outs or []]
            return f"{callee.c_name}({', '.join(cargs)})"
        raise self.fail(node, "call of an untranslatable function")

    # ------------------------------------------------------------------ statements
    def declare(self, name: str) -> None:
        if name in self.views or (name in ARRAY_PARAMS and name in self.params):
            raise CodegenError(f"{self.key}: local variable named {name!r} (an array of this function)")
        if name not in self.params and name not in self.locals:
            self.locals.append(name)

    def set_returns(self, node: ast.AST, n: int) -> None:
        if self.n_returns is not None and self.n_returns != n:
            raise self.fail(node, "returns differ in arity")
        self.n_returns = n

    def const_number(self, node: ast.expr) -> float | None:
        """The value of a number known at translation time (a literal, a module constant, a fixed slot)."""
        if isinstance(node, ast.Constant):
            value = node.value
            return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
        if isinstance(node, ast.Subscript):
            slot = self.p_slot(node)
            return self.tr.fixed.get(slot[1]) if slot is not None else None
        if isinstance(node, ast.Name) and (node.id in self.params or node.id in self.locals or node.id in self.views):
            return None
        if isinstance(node, (ast.Name, ast.Attribute)):
            value = self.global_value(node)
            return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
        return None

    def const_test(self, node: ast.expr) -> bool | None:
        """The outcome of an ``if`` test comparing two numbers known at translation time, else None."""
        if not (isinstance(node, ast.Compare) and len(node.ops) == 1):
            return None
        a, b = self.const_number(node.left), self.const_number(node.comparators[0])
        ops = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le}
        ops |= {ast.Gt: operator.gt, ast.GtE: operator.ge}
        op = ops.get(type(node.ops[0]))
        return None if a is None or b is None or op is None else bool(op(a, b))

    def assign_name(self, name: str, value: ast.expr, pad: str) -> list[str]:
        """``name = value``: a folded constant, a view of ``p`` (a constant slice), or a C assignment."""
        if name in self.single and name not in self.params:
            folded = self.const_int(value)
            if folded is not None:
                self.consts[name] = folded
                return []
            if isinstance(value, ast.Subscript) and isinstance(value.slice, ast.Slice):
                self.views[name] = self.slice_view(value)
                return []
        self.declare(name)
        return [f"{pad}{_c_ident(name)} = {self.expr(value)};"]

    def slice_view(self, node: ast.Subscript) -> tuple[str, View]:
        """``p[A:B]`` (or a slice of a view of p) with constant bounds, as a view."""
        sl = node.slice
        assert isinstance(sl, ast.Slice)
        if not isinstance(node.value, ast.Name) or node.value.id not in self.views or sl.step is not None:
            raise self.fail(node, "only constant slices of p are supported")
        lo = 0 if sl.lower is None else self.const_int(sl.lower)
        hi = None if sl.upper is None else self.const_int(sl.upper)
        if lo is None or (sl.upper is not None and hi is None):
            raise self.fail(node, "slice bounds are not constant slots")
        pointer, base = self.views[node.value.id]
        return pointer, View(base.offset + lo, None if hi is None else hi - lo)

    def assign(self, st: ast.Assign, pad: str) -> list[str]:
        if len(st.targets) != 1:
            raise self.fail(st, "multiple assignment")
        tgt = st.targets[0]
        if isinstance(tgt, ast.Name):
            return self.assign_name(tgt.id, st.value, pad)
        if isinstance(tgt, ast.Subscript):
            return [f"{pad}{self.element(tgt)} = {self.expr(st.value)};"]
        if not isinstance(tgt, ast.Tuple) or not all(isinstance(e, ast.Name) for e in tgt.elts):
            raise self.fail(st, "unsupported assignment")
        names = [e.id for e in tgt.elts if isinstance(e, ast.Name)]
        if isinstance(st.value, ast.Call):
            for name in names:
                self.declare(name)
            return [f"{pad}{self.call(st.value, outs=names)};"]
        if not isinstance(st.value, ast.Tuple) or len(st.value.elts) != len(names):
            raise self.fail(st, "tuple assignment from other than a call or a tuple of the same length")
        if any(isinstance(n, ast.Name) and n.id in names for n in ast.walk(st.value)):
            raise self.fail(st, "tuple assignment whose values read its targets")
        return [line for name, v in zip(names, st.value.elts, strict=True) for line in self.assign_name(name, v, pad)]

    def aug_assign(self, st: ast.AugAssign, pad: str) -> str:
        ops = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*=", ast.Div: "/="}
        op = ops.get(type(st.op))
        if op is None:
            raise self.fail(st, "unsupported augmented assignment")
        if isinstance(st.target, ast.Subscript):
            lhs = self.element(st.target)
        elif isinstance(st.target, ast.Name) and st.target.id in self.locals + self.params:
            lhs = _c_ident(st.target.id)
        else:
            raise self.fail(st, "unsupported augmented assignment target")
        return f"{pad}{lhs} {op} {self.expr(st.value)};"

    def return_stmt(self, st: ast.Return, pad: str) -> list[str]:
        if st.value is None:
            self.set_returns(st, 0)
            return [f"{pad}return;"]
        if isinstance(st.value, ast.Tuple):
            self.set_returns(st, len(st.value.elts))
            outs = [f"{pad}*ret{i} = {self.expr(e)};" for i, e in enumerate(st.value.elts)]
            return [*outs, f"{pad}return;"]
        self.set_returns(st, 1)
        return [f"{pad}return {self.expr(st.value)};"]

    def stmts(self, body: list[ast.stmt], depth: int) -> list[str]:
        """The C lines of ``body``; sets :attr:`ended` if it ends in a return (what follows is dropped)."""
        out: list[str] = []
        pad = "    " * depth
        self.ended = False
        for st in body:
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                continue  # docstring
            if isinstance(st, ast.Assign):
                out += self.assign(st, pad)
            elif isinstance(st, ast.AugAssign):
                out.append(self.aug_assign(st, pad))
            elif isinstance(st, ast.If):
                taken = self.const_test(st.test)
                if taken is not None:  # a test on constants of this build: only its branch
                    out += self.stmts(st.body if taken else st.orelse, depth)
                    if self.ended:
                        break
                    continue
                out.append(f"{pad}if ({self.expr(st.test)}) {{")
                out += self.stmts(st.body, depth + 1)
                if st.orelse:
                    out.append(f"{pad}}} else {{")
                    out += self.stmts(st.orelse, depth + 1)
                out.append(f"{pad}}}")
                self.ended = False
            elif isinstance(st, ast.Return):
                out += self.return_stmt(st, pad)
                self.ended = True
                break
            elif not isinstance(st, ast.Pass):
                raise self.fail(st, "unsupported statement")
        return out

    def run(self, c_name: str) -> CFunction:
        node = self.node
        if node.args.vararg or node.args.kwarg or node.args.kwonlyargs or node.args.defaults:
            raise self.fail(node, "only plain positional parameters are supported")
        body = self.stmts(node.body, 1)
        n_returns = self.n_returns or 0
        decl = []
        for name in self.params:
            view = f"const iwip_gains *{name}" if name in self.views else None
            decl.append(view or ARRAY_PARAMS.get(name, f"iwip_real {_c_ident(name)}"))
        if n_returns > 1:
            decl += [f"iwip_real *ret{i}" for i in range(n_returns)]
        rtype = "iwip_real" if n_returns == 1 else "void"
        lines = [f"static {rtype} {c_name}({', '.join(decl) or 'void'})", "{"]
        lines += [f"    (void){_c_ident(n)};" for n in self.params if n not in self.used]
        lines += [f"    iwip_real {_c_ident(n)};" for n in self.locals]
        lines += body
        lines.append("}")
        return CFunction(node.name, c_name, self.params, n_returns, "\n".join(lines) + "\n")
