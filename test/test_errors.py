# Copyright 2026 flapper_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Every error the package raises is a ``FlapperError``; the front ends catch that and OSError.

A built-in error raised for a value out of its domain (``raise ValueError(...)``) would pass
``cli/exits.py`` as a traceback; the package raises ``ConfigurationError`` (a
``FlapperError`` and a ``ValueError``) instead.  ``RuntimeError`` stays for a call made in
the wrong state (a bug of the caller, as in Python's own library), and a built-in raised
inside a ``try`` that catches it there is control flow, not an error that leaves.
"""

from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path
import pkgutil

import flapper_ros
from flapper_ros.cli.exits import FAILURE, run_command, USAGE
from flapper_ros.core.errors import ConfigurationError, FlapperError, SolverError
import pytest

PACKAGE = Path(flapper_ros.__file__).parent
# Built-in errors no module may raise for its callers to catch.
BUILT_IN = {'ValueError', 'Exception', 'ArithmeticError', 'TypeError', 'KeyError',
            'LookupError', 'ZeroDivisionError', 'OverflowError', 'BaseException'}


def _caught_here(handlers: list[ast.ExceptHandler], name: str) -> bool:
    for handler in handlers:
        kinds = handler.type
        names = ([kinds] if not isinstance(kinds, ast.Tuple) else kinds.elts) if kinds else []
        if kinds is None or any(isinstance(k, ast.Name) and k.id == name for k in names):
            return True
    return False


def escaping_raises(tree: ast.AST) -> list[tuple[int, str]]:
    """Return ``(line, name)`` of each built-in error raised and not caught around it."""
    found = []

    def visit(node: ast.AST, catching: list[list[ast.ExceptHandler]]) -> None:
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name) and exc.id in BUILT_IN and not any(
                    _caught_here(handlers, exc.id) for handlers in catching):
                found.append((node.lineno, exc.id))
        if isinstance(node, ast.Try):
            for child in node.body:
                visit(child, [*catching, node.handlers])
            for child in (*node.handlers, *node.orelse, *node.finalbody):
                visit(child, catching)
            return
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            catching = []  # a function raises to its caller, wherever it is defined
        for child in ast.iter_child_nodes(node):
            visit(child, catching)

    visit(tree, [])
    return found


def test_the_check_finds_an_escaping_built_in_error():
    code = ('def f(x):\n'
            '    if x:\n'
            "        raise ValueError('bad')\n"
            '    try:\n'
            '        raise ValueError\n'
            '    except ValueError:\n'
            '        pass\n'
            '    try:\n'
            '        raise TypeError()\n'
            '    except KeyError:\n'
            '        pass\n'
            "    raise RuntimeError('not started')\n")
    assert escaping_raises(ast.parse(code)) == [(3, 'ValueError'), (9, 'TypeError')]


def test_no_module_raises_a_built_in_error_for_its_callers():
    found = []
    for path in sorted(PACKAGE.rglob('*.py')):
        for line, name in escaping_raises(ast.parse(path.read_text(encoding='utf-8'))):
            found.append(f'{path.relative_to(PACKAGE.parent)}:{line}: raise {name}')
    assert found == [], '\n'.join(found)


def test_every_error_class_of_the_package_is_a_flapper_error():
    names = ['flapper_ros'] + [info.name for info in pkgutil.walk_packages(
        flapper_ros.__path__, 'flapper_ros.')]
    classes = []
    for name in names:
        module = importlib.import_module(name)
        classes += [c for _, c in inspect.getmembers(module, inspect.isclass)
                    if issubclass(c, BaseException) and c.__module__ == name]
    assert len(classes) >= 10, classes  # the walk found the package's errors
    # A private one (_NotFound) is control flow caught in its own module: it never leaves.
    outside = [f'{c.__module__}.{c.__qualname__}' for c in classes
               if not issubclass(c, FlapperError) and not c.__name__.startswith('_')]
    assert outside == []


@pytest.mark.parametrize('error, status', [
    (ConfigurationError('stiffness must be > 0, got 0'), USAGE),
    (SolverError('no periodic orbit'), FAILURE),
    (FileNotFoundError(2, 'No such file or directory', 'bag'), FAILURE),
])
def test_the_front_end_maps_the_root_and_os_errors(error, status, capsys):
    def body() -> int:
        raise error

    assert run_command('flapper x', body) == status
    assert capsys.readouterr().err.count('\n') == 1


def test_a_built_in_error_is_not_taken_for_a_users_mistake():
    # A ValueError the package did not raise is a bug: its traceback, not "error: ...".
    def body() -> int:
        raise ValueError('from a library')

    with pytest.raises(ValueError, match='from a library'):
        run_command('flapper x', body)
