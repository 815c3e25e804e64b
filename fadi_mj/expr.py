"""A small whitelisted expression language for time and state functions in scenario files.

Grammar: numbers, ``+ - * / **``, parentheses, the variable ``t`` [s], the states ``x1..xn``,
the constants ``pi`` and ``e``, the functions in :data:`FUNCTIONS`, and in measurement noise only
the seeded random draws ``randn()`` and ``rand()``. Text is parsed with
Python's :mod:`ast` into a tree of its own node types and evaluated by closures; nothing is ever
passed to ``eval`` or ``exec``. Time derivatives are taken symbolically (:func:`derivative`).
"""

from __future__ import annotations

import ast
import math
import random
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

#: Functions an expression may call, with their arity.
FUNCTIONS: dict[str, tuple[Callable[..., float], int]] = {
    "sin": (math.sin, 1),
    "cos": (math.cos, 1),
    "tan": (math.tan, 1),
    "asin": (math.asin, 1),
    "acos": (math.acos, 1),
    "atan": (math.atan, 1),
    "sinh": (math.sinh, 1),
    "cosh": (math.cosh, 1),
    "tanh": (math.tanh, 1),
    "exp": (math.exp, 1),
    "log": (math.log, 1),
    "sqrt": (math.sqrt, 1),
    "abs": (abs, 1),
    "sign": (lambda a: (a > 0) - (a < 0), 1),
}
CONSTANTS = {"pi": math.pi, "e": math.e}


MAX_LENGTH = 2000  # characters; longer text is refused before parsing
#: Largest time derivative (tree nodes) made for a reference: differentiating can square the
#: size (the product and chain rules), and numba's compile time and memory grow faster than
#: the size (measured: 899 nodes, sin nested 40 deep, 15 s and 0.6 GB; 3399 nodes, 80 deep,
#: over 4 GB), so larger ones are refused instead of exhausting the machine.
MAX_DERIVATIVE_NODES = 1000


class ExpressionError(ValueError):
    """An expression that is not in the language, or that cannot be differentiated."""


# ---------------------------------------------------------------- the tree -------------------
@dataclass(frozen=True)
class Num:
    value: float


@dataclass(frozen=True)
class Var:
    name: str  # "t" or "x<k>"


@dataclass(frozen=True)
class Bin:
    op: str  # one of + - * / **
    a: Node
    b: Node


@dataclass(frozen=True)
class Neg:
    a: Node


@dataclass(frozen=True)
class Fn:
    name: str
    a: Node


@dataclass(frozen=True)
class Rand:
    kind: str  # "randn" (standard normal) or "rand" (uniform on [0, 1))


Node = Num | Var | Bin | Neg | Fn | Rand

#: Random functions (no arguments), allowed only where ``parse(..., allow_random=True)``.
RANDOM = ("randn", "rand")

_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}


@dataclass(frozen=True)
class Expression:
    """A parsed expression: its source text, tree and variables."""

    text: str
    tree: Node
    n_states: int

    def uses_states(self) -> bool:
        """True if the expression reads any x_k."""
        return _uses_states(self.tree)

    def compile(self, rng: random.Random | None = None
                ) -> Callable[[float, Sequence[float]], float]:
        """A fast ``fn(t, x) -> float`` evaluating the expression.

        ``rng`` draws ``randn()`` and ``rand()``; it is required if the expression uses them.
        """
        if _uses_random(self.tree) and rng is None:
            raise ExpressionError(f"{self.text!r} draws random numbers: a seeded rng is needed")
        return _compile(self.tree, rng)

    def uses_random(self) -> bool:
        """True if the expression calls ``randn()`` or ``rand()``."""
        return _uses_random(self.tree)

    def derivative(self) -> Expression:
        """d/dt of a function of t alone (references); raises if it reads states."""
        if self.uses_states() or self.uses_random():
            raise ExpressionError(f"cannot differentiate {self.text!r} in time: it reads states "
                                  f"or draws random numbers")
        try:
            d = _simplify(_d(self.tree))
        except RecursionError:
            raise ExpressionError(f"{self.text!r} is nested too deeply to differentiate"
                                  ) from None
        size = _size(d)
        if size > MAX_DERIVATIVE_NODES:
            raise ExpressionError(f"{_short(self.text)}: its time derivative has {size:,} "
                                  f"operations, more than the {MAX_DERIVATIVE_NODES:,} that "
                                  f"compile in reasonable time and memory; simplify it or "
                                  f"give the derivative (reference.dy)")
        return Expression(f"d/dt({self.text})", d, self.n_states)

    def __str__(self) -> str:
        return self.text


def _size(node: Node) -> int:
    """Nodes of a tree (without recursion: trees may be deep)."""
    count, todo = 0, [node]
    while todo:
        n = todo.pop()
        count += 1
        todo.extend(getattr(n, f) for f in ("a", "b") if hasattr(n, f))
    return count


def _short(text: str, n: int = 40) -> str:
    return repr(text if len(text) <= n else text[:n] + "...")


def parse(text: object, n_states: int = 0, key: str = "expression",
          allow_random: bool = False, names: tuple[str, ...] = (),
          allow_time: bool = True) -> Expression:
    """Parse ``text`` into an :class:`Expression`.

    Parameters
    ----------
    text : str, int or float
        The expression; a bare number is accepted.
    n_states : int
        Highest state index allowed (``x1..x<n_states>``); 0 forbids states.
    key : str
        Scenario key, named in every error message.
    allow_random : bool
        Allow ``randn()`` and ``rand()`` (measurement noise only).
    names : tuple of str
        Further variables allowed (a system's ``u`` and its named constants).
    allow_time : bool
        Allow ``t`` (False for a system's f_i, which do not read time).

    Raises
    ------
    ExpressionError
        With a message naming ``key`` and the offending text.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ExpressionError(f"{key}: expected an expression string or a number, "
                              f"got {type(text).__name__}")
    if isinstance(text, (int, float)):
        if not math.isfinite(text):
            raise ExpressionError(f"{key}: {text!r} is not a finite number")
        return Expression(repr(text), Num(float(text)), n_states)
    src = text.strip()
    if not src:
        raise ExpressionError(f"{key}: empty expression")
    if len(src) > MAX_LENGTH:
        raise ExpressionError(f"{key}: expression longer than {MAX_LENGTH} characters")
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{key}: syntax error in {src!r}: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"{key}: cannot parse {src!r}") from None
    try:
        node = _convert(tree.body, n_states, key, src, allow_random, frozenset(names),
                        allow_time)
    except RecursionError:
        raise ExpressionError(f"{key}: expression {src!r} is nested too deeply") from None
    return Expression(src, _simplify(node), n_states)


def _convert(node: ast.AST, n: int, key: str, src: str, rnd: bool = False,
             names: frozenset[str] = frozenset(), allow_time: bool = True) -> Node:
    def sub(child: ast.AST) -> Node:
        return _convert(child, n, key, src, rnd, names, allow_time)

    def bad(what: str) -> ExpressionError:
        seg = ast.get_source_segment(src, node) or src
        return ExpressionError(f"{key}: {what} is not allowed in {src!r} (at {seg!r})")

    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad(f"the literal {v!r}")
        fv = float(v)
        if not math.isfinite(fv):
            raise bad(f"the non-finite number {v!r}")
        return Num(fv)
    if isinstance(node, ast.Name):
        name = node.id
        if name in names:
            return Var(name)
        if name == "t":
            if not allow_time:
                raise bad("the time 't' (a system's f_i do not read time; time-varying terms "
                          "belong in the disturbances)")
            return Var("t")
        if name in CONSTANTS:
            return Num(CONSTANTS[name])
        if name.startswith("x") and name[1:].isdigit() and not name[1:].startswith("0"):
            k = int(name[1:])
            if 1 <= k <= n:
                return Var(name)
            if n == 0:
                raise bad(f"the state {name!r} (this key is a function of t only)")
            raise bad(f"the state {name!r} (the system has x1..x{n})")
        raise bad(f"the name {name!r}")
    if isinstance(node, ast.BinOp):
        op = _BINOPS.get(type(node.op))
        if op is None:
            raise bad(f"the operator {type(node.op).__name__}")
        return Bin(op, sub(node.left), sub(node.right))
    if isinstance(node, ast.UnaryOp):
        if isinstance(node.op, ast.USub):
            return Neg(sub(node.operand))
        if isinstance(node.op, ast.UAdd):
            return sub(node.operand)
        raise bad(f"the operator {type(node.op).__name__}")
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            raise bad("calling anything but a named function")
        fname = node.func.id
        if fname in RANDOM:
            if not rnd:
                raise bad(f"the random function {fname!r} (allowed in noise.n only)")
            if node.args or node.keywords:
                raise bad(f"calling {fname} with arguments (it takes none)")
            return Rand(fname)
        if fname not in FUNCTIONS:
            raise bad(f"the function {fname!r} (allowed: {', '.join(sorted(FUNCTIONS))})")
        if node.keywords:
            raise bad("keyword arguments")
        arity = FUNCTIONS[fname][1]
        if len(node.args) != arity or any(isinstance(a, ast.Starred) for a in node.args):
            raise bad(f"calling {fname} with {len(node.args)} arguments (it takes {arity})")
        return Fn(fname, sub(node.args[0]))
    raise bad(f"a {type(node).__name__} expression")


# ---------------------------------------------------------------- evaluation ------------------
def _compile(node: Node, rng: random.Random | None = None
             ) -> Callable[[float, Sequence[float]], float]:
    """``fn(t, x)``: the tree's generated code (:class:`CodeGen`, what the compiled loop
    runs) run uncompiled, with :mod:`fadi_mj.expr_runtime`'s functions (their uncompiled
    references): the one evaluator of the language, so Python and the loop give the same
    bits. ``rng`` draws ``randn()`` and ``rand()`` (the runtime's draws reproduce
    :class:`random.Random`'s)."""
    from . import expr_runtime
    from .core.jit import pure

    gen = CodeGen("c")
    source = gen.function("_expression", "t, x, out, c, rs", [node])
    scope: dict[str, object] = {name: pure(getattr(expr_runtime, name))
                                for name in runtime_calls(source)}
    if rng is not None:
        scope["randn"] = lambda rs: rng.gauss(0.0, 1.0)
        scope["rand"] = lambda rs: rng.random()
    exec(compile(source, "<fadi-mj expression>", "exec"), scope)
    fn = scope["_expression"]
    c = [float(v) for v in gen.constants]

    def value(t: float, x: Sequence[float]) -> float:
        out = [0.0]
        fn(t, x, out, c, None)
        return out[0]

    return value


def _uses_random(node: Node) -> bool:
    if isinstance(node, Rand):
        return True
    if isinstance(node, (Num, Var)):
        return False
    if isinstance(node, Bin):
        return _uses_random(node.a) or _uses_random(node.b)
    return _uses_random(node.a)


def _uses_states(node: Node) -> bool:
    if isinstance(node, Var):
        return node.name != "t"
    if isinstance(node, (Num, Rand)):
        return False
    if isinstance(node, Bin):
        return _uses_states(node.a) or _uses_states(node.b)
    return _uses_states(node.a)


# ---------------------------------------------------------------- calculus --------------------
def _d(node: Node, var: str | None = None) -> Node:
    """d/d(var) of a tree (``var`` None: every variable is t, a tree of t alone)."""
    if isinstance(node, (Num, Rand)):
        return Num(0.0)
    if isinstance(node, Var):
        return Num(1.0 if var is None or node.name == var else 0.0)
    if isinstance(node, Neg):
        return Neg(_d(node.a, var))
    if isinstance(node, Bin):
        a, b, op = node.a, node.b, node.op
        da, db = _d(a, var), _d(b, var)
        if op in "+-":
            return Bin(op, da, db)
        if op == "*":
            return Bin("+", Bin("*", da, b), Bin("*", a, db))
        if op == "/":
            return Bin("/", Bin("-", Bin("*", da, b), Bin("*", a, db)), Bin("**", b, Num(2.0)))
        if isinstance(b, Num):  # a**c
            return Bin("*", Bin("*", Num(b.value), Bin("**", a, Num(b.value - 1.0))), da)
        # a**b = exp(b log a)
        return Bin("*", node, Bin("+", Bin("*", db, Fn("log", a)), Bin("/", Bin("*", b, da), a)))
    a = node.a
    da = _d(a, var)
    name = node.name
    outer: Node
    if name == "sin":
        outer = Fn("cos", a)
    elif name == "cos":
        outer = Neg(Fn("sin", a))
    elif name == "tan":
        outer = Bin("+", Num(1.0), Bin("**", Fn("tan", a), Num(2.0)))
    elif name == "asin":
        outer = Bin("/", Num(1.0), Fn("sqrt", Bin("-", Num(1.0), Bin("**", a, Num(2.0)))))
    elif name == "acos":
        outer = Neg(Bin("/", Num(1.0), Fn("sqrt", Bin("-", Num(1.0), Bin("**", a, Num(2.0))))))
    elif name == "atan":
        outer = Bin("/", Num(1.0), Bin("+", Num(1.0), Bin("**", a, Num(2.0))))
    elif name == "sinh":
        outer = Fn("cosh", a)
    elif name == "cosh":
        outer = Fn("sinh", a)
    elif name == "tanh":
        outer = Bin("-", Num(1.0), Bin("**", Fn("tanh", a), Num(2.0)))
    elif name == "exp":
        outer = Fn("exp", a)
    elif name == "log":
        outer = Bin("/", Num(1.0), a)
    elif name == "sqrt":
        outer = Bin("/", Num(0.5), Fn("sqrt", a))
    elif name == "abs":
        outer = Fn("sign", a)
    elif name == "sign":
        outer = Num(0.0)
    else:  # pragma: no cover - FUNCTIONS and this table are kept together
        raise ExpressionError(f"no derivative rule for {name}")
    return Bin("*", outer, da)


def _simplify(node: Node) -> Node:
    """Constant folding and the identities x+0, x*1, x*0, x**1."""
    if isinstance(node, (Num, Var, Rand)):
        return node
    if isinstance(node, Neg):
        a = _simplify(node.a)
        if isinstance(a, Num):
            return Num(-a.value)
        if isinstance(a, Neg):
            return a.a
        return Neg(a)
    if isinstance(node, Fn):
        a = _simplify(node.a)
        if isinstance(a, Num):
            try:
                return Num(float(FUNCTIONS[node.name][0](a.value)))
            except (ValueError, OverflowError):
                pass
        return Fn(node.name, a)
    a, b, op = _simplify(node.a), _simplify(node.b), node.op
    if isinstance(a, Num) and isinstance(b, Num):
        try:
            v = {"+": a.value + b.value, "-": a.value - b.value, "*": a.value * b.value}.get(op)
            if v is None:
                v = a.value / b.value if op == "/" else float(a.value**b.value)
            if isinstance(v, float) and math.isfinite(v):
                return Num(v)
        except (ZeroDivisionError, OverflowError, TypeError):
            pass
    zero = Num(0.0)
    one = Num(1.0)
    if op == "+":
        if a == zero:
            return b
        if b == zero:
            return a
    elif op == "-":
        if b == zero:
            return a
        if a == zero:
            return Neg(b)
    elif op == "*":
        if a == zero or b == zero:
            return zero
        if a == one:
            return b
        if b == one:
            return a
    elif op == "/":
        if a == zero:
            return zero
        if b == one:
            return a
    elif op == "**":
        if b == one:
            return a
        if b == zero:
            return one
    return Bin(op, a, b)


# ---------------------------------------------------------------- generated source ----------
#: Names of the runtime kernels (``fadi_mj.expr_runtime``) that generated code calls.
RUNTIME_NAMES = {**{name: f"f_{name}" for name in FUNCTIONS}, "/": "f_div", "**": "f_pow",
                 "randn": "randn", "rand": "rand"}


class CodeGen:
    """Straight-line Python source of expression trees, for the compiled loop.

    Each node becomes one assignment to a fresh temporary, in the order Python evaluates the
    tree (left operand first), so random draws happen in the same order as the interpreter's.
    Numbers are read from the constants array ``c`` (their values go to :attr:`constants`,
    not into the source: scenarios whose numbers differ, but are equal or unequal in the same
    places, share one compiled module); ``t`` is ``t``, ``x<k>`` is ``x[k-1]``, and ``names``
    may map further variables. Nothing of the user's text reaches the source: only the tree's
    node kinds, the whitelisted function names and indices do.

    Within one function (one list :attr:`lines`), a subtree met again is not computed again: it
    reads the temporary of its first occurrence (``sin(5*t)`` in two disturbances is one call
    of sin). Equal numbers (equal bits: 0.0 and -0.0 differ) share one entry of the constants
    array, so that equal subtrees are recognised; the source therefore depends on which
    numbers are equal. Subtrees holding a random draw are always computed again (each draw is
    its own). The values are those of the tree evaluated as written: the functions are pure.
    """

    def __init__(self, const: str = "c", names: dict[str, str] | None = None) -> None:
        self.const = const
        self.names = dict(names or {})
        self.constants: list[float] = []
        self.lines: list[str] = []
        self._n = 0
        self._slots: dict[str, int] = {}  # a number's bits (float.hex) -> its entry
        self._memo: dict[tuple[object, ...], str] = {}
        self._memo_lines: list[str] | None = None  # the function the memo's names live in

    def _tmp(self, rhs: str) -> str:
        name = f"_v{self._n}"
        self._n += 1
        self.lines.append(f"{name} = {rhs}")
        return name

    def text(self, node: Node, limit: int = 160) -> str:
        """``node`` as infix text with each number as the constant it reads (``c[k]``), for a
        comment beside its code: the same for every scenario whose code is the same (the
        numbers' values are arguments, not source). Shortened past ``limit`` characters."""
        def show(n: Node, top: bool = False) -> str:
            if isinstance(n, Num):
                bits = float(n.value).hex()
                return f"{self.const}[{self._slots[bits]}]" if bits in self._slots else "?"
            if isinstance(n, Var):
                return self.names.get(n.name, n.name)
            if isinstance(n, Rand):
                return f"{n.kind}()"
            if isinstance(n, Neg):
                return f"-{show(n.a)}"
            if isinstance(n, Fn):
                return f"{n.name}({show(n.a, True)})"
            out = f"{show(n.a)} {n.op} {show(n.b)}"
            return out if top else f"({out})"

        try:
            out = show(node, True)
        except RecursionError:
            return "(nested too deeply to show)"
        return out if len(out) <= limit else out[:limit - 3] + "..."

    def emit(self, node: Node) -> str:
        """Append the code of ``node`` (where not already in this function); returns the name
        holding its value."""
        if self._memo_lines is not self.lines:
            self._memo, self._memo_lines = {}, self.lines
        return self._gen(node)[0]

    def _gen(self, node: Node) -> tuple[str, tuple[object, ...] | None]:
        """The name of ``node``'s value and its key: equal for equal subtrees (numbers by their
        entry), None where the subtree draws random numbers (one frame per level of the tree,
        as the parser's and the interpreter's recursion)."""
        if isinstance(node, Num):
            bits = float(node.value).hex()
            if bits not in self._slots:
                self.constants.append(float(node.value))
                self._slots[bits] = len(self.constants) - 1
            return f"{self.const}[{self._slots[bits]}]", ("n", self._slots[bits])
        if isinstance(node, Var):
            if node.name in self.names:
                return self.names[node.name], ("v", node.name)
            if node.name == "t":
                return "t", ("v", "t")
            return f"x[{int(node.name[1:]) - 1}]", ("v", node.name)
        if isinstance(node, Rand):
            return self._tmp(f"{RUNTIME_NAMES[node.kind]}(rs)"), None
        if isinstance(node, (Neg, Fn)):
            a, ka = self._gen(node.a)
            op = node.name if isinstance(node, Fn) else "-"
            key = None if ka is None else ("f", op, ka)
            if key in self._memo:
                return self._memo[key], key
            rhs = f"-{a}" if isinstance(node, Neg) else f"{RUNTIME_NAMES[node.name]}({a})"
        else:
            a, ka = self._gen(node.a)
            b, kb = self._gen(node.b)
            key = None if ka is None or kb is None else ("b", node.op, ka, kb)
            if key in self._memo:
                return self._memo[key], key
            rhs = (f"{a} {node.op} {b}" if node.op in ("+", "-", "*")
                   else f"{RUNTIME_NAMES[node.op]}({a}, {b})")
        name = self._tmp(rhs)
        if key is not None:
            self._memo[key] = name
        return name, key

    def assignments(self, trees: Sequence[tuple[int, Node]], out: str = "out") -> list[str]:
        """The lines writing ``out[i]`` = the value of each ``(i, tree)``, in one function
        (shared subtrees computed once), each expression's code under its :meth:`text`."""
        self.lines = []
        for i, tree in trees:
            start = len(self.lines)
            value = self.emit(tree)
            self.lines.insert(start, f"# {out}[{i}] = {self.text(tree)}")
            self.lines.append(f"{out}[{i}] = {value}")
        return self.lines

    def function(self, name: str, args: str, trees: list[Node], out: str = "out") -> str:
        """Source of ``def name(args)`` writing ``out[i]`` = value of ``trees[i]`` (the
        expressions evaluated from Python, :meth:`Expression.compile`)."""
        lines = self.assignments(list(enumerate(trees)), out)
        body = "\n".join(f"    {line}" for line in lines) or "    pass"
        return f"def {name}({args}):\n{body}\n    return 0\n"


def runtime_calls(source: str) -> list[str]:
    """The runtime kernels a generated source calls (what its module must import)."""
    used = set(re.findall(r"\b(f_[a-z]+|randn|rand)\(", source))
    return sorted(used & set(RUNTIME_NAMES.values()))


def substitute(node: Node, mapping: dict[str, Node]) -> Node:
    """``node`` with every variable named in ``mapping`` (``"x1"``, ...) replaced by a tree."""
    if isinstance(node, Var):
        return mapping.get(node.name, node)
    if isinstance(node, (Num, Rand)):
        return node
    if isinstance(node, Bin):
        return Bin(node.op, substitute(node.a, mapping), substitute(node.b, mapping))
    if isinstance(node, Neg):
        return Neg(substitute(node.a, mapping))
    return Fn(node.name, substitute(node.a, mapping))


def partial(node: Node, var: str) -> Node:
    """The partial derivative of a tree with respect to the variable ``var``, simplified.

    Raises
    ------
    ExpressionError
        Where the tree is too deep to differentiate.
    """
    try:
        return _simplify(_d(node, var))
    except RecursionError:
        raise ExpressionError("expression too deep to differentiate") from None


def variables(node: Node) -> set[str]:
    """The names of the variables a tree reads (``t``, ``x1``, ``u``, constants)."""
    if isinstance(node, Var):
        return {node.name}
    if isinstance(node, (Num, Rand)):
        return set()
    if isinstance(node, Bin):
        return variables(node.a) | variables(node.b)
    return variables(node.a)


def time_derivative(node: Node) -> Node:
    """d/dt of a tree of t alone (no states, no random draws), simplified."""
    if _uses_states(node) or _uses_random(node):
        raise ExpressionError("time_derivative needs a function of t alone")
    try:
        return _simplify(_d(node))
    except RecursionError:
        raise ExpressionError("expression too deep to differentiate") from None


def evaluate_at(node: Node, point: dict[str, float]) -> float:
    """Value of a tree at the variable values ``point`` (name -> value)."""
    return evaluate(substitute(node, {k: Num(float(v)) for k, v in point.items()}), 0.0)


#: The evaluators of trees met by :func:`evaluate`, by identity (the tree kept alive beside
#: its function, so an id is never reused while its entry stands): a loop that evaluates one
#: tree at many t generates and compiles its code once.
_EVALUATORS: dict[int, tuple[Node, Callable[[float, Sequence[float]], float]]] = {}


def evaluate(node: Node, t: float) -> float:
    """Value of a tree of t alone at ``t`` [s]."""
    hit = _EVALUATORS.get(id(node))
    if hit is None or hit[0] is not node:
        if len(_EVALUATORS) >= 256:
            _EVALUATORS.clear()
        hit = _EVALUATORS[id(node)] = (node, _compile(node))
    return hit[1](t, ())
