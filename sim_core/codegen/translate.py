"""Translate the kernel's jitted law functions (a restricted Python subset) into C99.

The subset is what ``sim_core/controllers/*.py`` and ``actuator.py`` use: float arithmetic,
``math.*``, ``abs``/``min``/``max``, indexing of the flat arrays ``p`` (parameters), ``c``
(controller state), ``m`` (measurement) and ``d`` (diagnostics) by integer constants
(``layout`` slots, a module's ``G_*``/``C_*`` offsets, locals bound to them), ``if``/``elif``
/``else``, local variables, ``return`` of a value or a tuple, and calls of other jitted
helpers (translated in turn). Anything else raises :class:`CodegenError` naming the line:
the export never silently drops a construct.
"""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
import types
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

    def translate(self, fn: Any, source: str | None = None, env: dict[str, Any] | None = None) -> CFunction:
        """Translate jitted (or plain) function ``fn``; ``source``/``env`` override its code and globals."""
        py = getattr(fn, "py_func", fn)
        key = f"{py.__module__}.{py.__name__}"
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
        fn_tr = _FunctionTranslator(self, defs[0], env if env is not None else py.__globals__, key)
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
    def __init__(self, tr: Translation, node: ast.FunctionDef, env: dict[str, Any], key: str) -> None:
        self.tr = tr
        self.node = node
        self.env = env
        self.key = key
        self.params = [a.arg for a in node.args.args]
        self.consts: dict[str, int] = {}
        self.locals: list[str] = []
        self.used: set[str] = set()
        self.n_returns: int | None = None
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
            try:
                value = self.resolve(node)
            except (CodegenError, AttributeError):
                return None
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            return None
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
            a, b = self.const_int(node.left), self.const_int(node.right)
            if a is None or b is None:
                return None
            return a + b if isinstance(node.op, ast.Add) else a - b
        return None

    # ------------------------------------------------------------------ expressions
    def element(self, node: ast.Subscript) -> str:
        if not isinstance(node.value, ast.Name) or node.value.id not in ARRAY_PARAMS:
            raise self.fail(node, "indexing is only supported on the arrays p, c, m, d")
        if node.value.id not in self.params:
            raise self.fail(node, "array is not a parameter of this function")
        idx = self.const_int(node.slice)
        if idx is None:
            raise self.fail(node, "index is not a constant slot")
        arr = node.value.id
        self.used.add(arr)
        if arr == "p":
            self.tr.p_slots.add(idx)
            return f"p->{self.tr.gain_name(idx)}"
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
            if node.id in self.params or node.id in self.locals:
                if node.id in ARRAY_PARAMS:
                    raise self.fail(node, "an array is only usable indexed or passed on")
                self.used.add(node.id)
                return _c_ident(node.id)
            value = self.resolve(node)
            return self.value_literal(node, value)
        if isinstance(node, ast.Attribute):
            return self.value_literal(node, self.resolve(node))
        if isinstance(node, ast.Subscript):
            return self.element(node)
        if isinstance(node, ast.BinOp):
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
            callee = self.tr.translate(target)
            if len(args) != len(callee.params):
                raise self.fail(node, "wrong number of arguments")
            if (callee.n_returns > 1) != (outs is not None):
                raise self.fail(node, "a tuple-returning helper must be unpacked into names")
            if outs is not None and len(outs) != callee.n_returns:
                raise self.fail(node, "unpacking into the wrong number of names")
            cargs = []
            for formal, actual in zip(callee.params, args, strict=True):
                if formal in ARRAY_PARAMS:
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
        if name in ARRAY_PARAMS:
            raise CodegenError(f"{self.key}: local variable named {name!r} (reserved for arrays)")
        if name not in self.params and name not in self.locals:
            self.locals.append(name)

    def set_returns(self, node: ast.AST, n: int) -> None:
        if self.n_returns is not None and self.n_returns != n:
            raise self.fail(node, "returns differ in arity")
        self.n_returns = n

    def stmts(self, body: list[ast.stmt], depth: int) -> list[str]:
        out: list[str] = []
        pad = "    " * depth
        for st in body:
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                continue  # docstring
            if isinstance(st, ast.Assign):
                if len(st.targets) != 1:
                    raise self.fail(st, "multiple assignment")
                tgt = st.targets[0]
                if isinstance(tgt, ast.Name):
                    folded = self.const_int(st.value)
                    if folded is not None and tgt.id in self.single and tgt.id not in self.params:
                        self.consts[tgt.id] = folded
                        continue
                    self.declare(tgt.id)
                    out.append(f"{pad}{_c_ident(tgt.id)} = {self.expr(st.value)};")
                elif isinstance(tgt, ast.Subscript):
                    out.append(f"{pad}{self.element(tgt)} = {self.expr(st.value)};")
                elif isinstance(tgt, ast.Tuple) and isinstance(st.value, ast.Call):
                    names = []
                    for e in tgt.elts:
                        if not isinstance(e, ast.Name):
                            raise self.fail(st, "tuple unpacking into non-names")
                        self.declare(e.id)
                        names.append(e.id)
                    out.append(f"{pad}{self.call(st.value, outs=names)};")
                else:
                    raise self.fail(st, "unsupported assignment")
            elif isinstance(st, ast.AugAssign):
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
                out.append(f"{pad}{lhs} {op} {self.expr(st.value)};")
            elif isinstance(st, ast.If):
                out.append(f"{pad}if ({self.expr(st.test)}) {{")
                out += self.stmts(st.body, depth + 1)
                if st.orelse:
                    out.append(f"{pad}}} else {{")
                    out += self.stmts(st.orelse, depth + 1)
                out.append(f"{pad}}}")
            elif isinstance(st, ast.Return):
                if st.value is None:
                    self.set_returns(st, 0)
                    out.append(f"{pad}return;")
                elif isinstance(st.value, ast.Tuple):
                    self.set_returns(st, len(st.value.elts))
                    for i, e in enumerate(st.value.elts):
                        out.append(f"{pad}*ret{i} = {self.expr(e)};")
                    out.append(f"{pad}return;")
                else:
                    self.set_returns(st, 1)
                    out.append(f"{pad}return {self.expr(st.value)};")
            elif isinstance(st, ast.Pass):
                continue
            else:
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
            decl.append(ARRAY_PARAMS.get(name, f"iwip_real {_c_ident(name)}"))
        if n_returns > 1:
            decl += [f"iwip_real *ret{i}" for i in range(n_returns)]
        rtype = "iwip_real" if n_returns == 1 else "void"
        lines = [f"static {rtype} {c_name}({', '.join(decl) or 'void'})", "{"]
        lines += [f"    (void){_c_ident(n)};" for n in self.params if n not in self.used]
        lines += [f"    iwip_real {_c_ident(n)};" for n in self.locals]
        lines += body
        lines.append("}")
        return CFunction(node.name, c_name, self.params, n_returns, "\n".join(lines) + "\n")
