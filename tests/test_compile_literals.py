"""The kernel compiles each law once, not once per literal constant it is called with.

numba types a Python constant argument (``False``, ``0``, a column offset) as a literal and
compiles the callee again for each value: before :mod:`nmsim._nonliteral` the wrench passes
were compiled five times, the Millard curve evaluation once per curve (five), the joint axis
once per axis (six) and the QP once per start, some 45 s of a first run's 265 s compile
(docs/performance.md). A kernel loaded from numba's cache keeps no trace of its callees'
signatures, so the check reads the sources: no compiled call to these functions passes a
Python ``bool`` or ``int``, written out or as a module constant (a numpy scalar is fine), and
one compile of a small case shows the fix works as the check assumes."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import numpy as np
from numba import njit
from numba.core import types

import nmsim

#: Functions each compiled as one version for the kernel (several call sites each).
FUNCTIONS = {"bezier_curve_eval", "curve_inverse", "wrench_forces", "reduced_wrench_forces", "_rnea_pass",
             "_kinematics", "_spatial_transform", "_axis_value", "_qp_solve_impl", "_reduce_basis",
             "tick_velocity_envelope"}
SRC = Path(nmsim.__file__).resolve().parent


def _literal_arguments():
    """``(file:line, function, argument)`` of every call that passes a Python bool or int."""
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text())
        rel = path.relative_to(SRC.parent).with_suffix("")
        module = importlib.import_module(".".join(rel.parts)) if rel.name != "__main__" else None
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            name = getattr(node.func, "id", None) or getattr(node.func, "attr", None)
            if name not in FUNCTIONS:
                continue
            for arg in node.args:
                if isinstance(arg, ast.Constant) and type(arg.value) in (bool, int):
                    bad.append((f"{rel}:{node.lineno}", name, ast.unparse(arg)))
                elif isinstance(arg, ast.Name) and type(getattr(module, arg.id, None)) in (bool, int):
                    bad.append((f"{rel}:{node.lineno}", name, arg.id))
    return bad


def test_no_call_passes_a_python_literal():
    assert _literal_arguments() == []


def test_numpy_scalars_are_not_literals():
    """The premise: a numpy scalar constant shares the callee's plain version."""
    @njit
    def callee(x, flag):
        return x + 1 if flag else x

    flag, seven = np.bool_(False), np.int64(7)

    @njit
    def caller(x):
        return callee(x, flag) + callee(seven, x > 0)

    caller(1)
    assert [tuple(types.unliteral(t) for t in s) for s in callee.signatures] == [(types.int64, types.boolean)]
    assert not any(isinstance(t, types.Literal) for s in callee.signatures for t in s)
