"""The house rules, checked against the code (DESIGN.md "Layout", STYLE.md "Architecture").

- ``hexapod_control`` and ``hexapod_sim`` never import each other (the controller installs
  without the simulator); both build on ``hexapod_kinematics``. The whole-graph entry points
  (bringup, its node list, the launch file, demo) are the exception, like a ROS bringup package.
- ROS (rclpy, ``*_msgs``, ``*_srvs``, rcl_interfaces, launch, ament_index_python) is imported only
  under ``*/nodes/``, ``*/ros/``, ``hexapod_control/bringup.py`` and ``launch/``: checked on the
  source (every import statement, also inside functions) and by importing every other module in
  a subprocess with those packages blocked, so indirect imports are caught too.
- Compiled kernels take their primitives from ``hexapod_kinematics.primitives``: no njit
  function elsewhere is named like one, and none writes one out (AST fingerprints of the
  formulas: a cross product or 3x3 determinant, Rodrigues' sin/cos pair, the vee of a matrix,
  an LU elimination or triangular substitution).
- Each ``package.xml`` declares what its package imports, nothing else.
- The README's Layout section and DESIGN.md's layout agree with the tree.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('hexapod_kinematics', 'hexapod_sim', 'hexapod_control')
ROS_TOPS = frozenset(
    ('rclpy', 'rcl_interfaces', 'launch', 'launch_ros', 'ament_index_python', 'rosidl_runtime_py')
)
ENTRY_POINTS = frozenset(
    ('hexapod_control/bringup.py', 'hexapod_control/graph.py', 'hexapod_control/demo.py')
)
"""The whole-graph entry points (and ``launch/``): they may name every package."""
DESIGN = ROOT.parent / 'shared' / 'DESIGN.md'


def _is_ros(module: str) -> bool:
    top = module.split('.')[0]
    return top in ROS_TOPS or top.endswith(('_msgs', '_srvs')) or top == 'builtin_interfaces'


def _modules(pkg: str):
    """(dotted name, path, path relative to the package's source dir) of every module."""
    src = ROOT / 'src' / pkg
    for path in sorted((src / pkg).rglob('*.py')):
        rel = path.relative_to(src).as_posix()
        name = rel[:-3].replace('/', '.')
        if name.endswith('.__init__'):
            name = name[: -len('.__init__')]
        yield name, path, rel
    for path in sorted((src / 'launch').glob('*.py')):
        yield None, path, path.relative_to(src).as_posix()


def _imports(path: Path) -> list[str]:
    """Every absolute import of a file, including those inside functions."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append(node.module)
    return out


def _may_import_ros(rel: str) -> bool:
    parts = rel.split('/')
    return (
        'nodes' in parts
        or 'ros' in parts
        or rel == 'hexapod_control/bringup.py'
        or (parts[0] == 'launch')
    )


def _entry_point(rel: str) -> bool:
    return rel in ENTRY_POINTS or rel.startswith('launch/')


ALL = [(pkg, *m) for pkg in PACKAGES for m in _modules(pkg)]
CORE = [m for m in ALL if not _may_import_ros(m[3])]


@pytest.mark.parametrize(
    ('pkg', 'module', 'path', 'rel'), [pytest.param(*m, id=f'{m[0]}/{m[3]}') for m in ALL]
)
def test_control_and_sim_never_import_each_other(pkg, module, path, rel):
    other = {'hexapod_control': 'hexapod_sim', 'hexapod_sim': 'hexapod_control'}.get(pkg)
    if other is None or _entry_point(rel):
        return
    bad = [m for m in _imports(path) if m.split('.')[0] == other]
    assert not bad, f'{pkg}/{rel} imports {bad}: the controller must install without the sim'


@pytest.mark.parametrize(
    ('pkg', 'module', 'path', 'rel'), [pytest.param(*m, id=f'{m[0]}/{m[3]}') for m in CORE]
)
def test_core_module_imports_no_ros(pkg, module, path, rel):
    bad = [m for m in _imports(path) if _is_ros(m)]
    assert not bad, f'{pkg}/{rel} is outside nodes/ and ros/ but imports ROS: {bad}'


_BLOCKING_IMPORTER = r"""
import importlib, importlib.abc, json, sys

blocked_tops = set(json.loads(sys.argv[1]))
ros = json.loads(sys.argv[2])

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        is_ros = ros and (top in blocked_tops or top.endswith(('_msgs', '_srvs')))
        if is_ros or (not ros and top in blocked_tops):
            raise ImportError(f'blocked by the architecture test: {name}')
        return None

sys.meta_path.insert(0, Block())
failed = {}
for name in json.loads(sys.argv[3]):
    try:
        importlib.import_module(name)
    except Exception as exc:  # report every failure, not only the first
        failed[name] = f'{type(exc).__name__}: {exc}'
print(json.dumps(failed))
"""


def _import_blocked(modules: list[str], blocked: list[str], ros: bool) -> dict[str, str]:
    out = subprocess.run(
        [sys.executable, '-c', _BLOCKING_IMPORTER, json.dumps(blocked), json.dumps(ros),
         json.dumps(modules)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_every_core_module_imports_with_ros_blocked():
    modules = [m[1] for m in CORE if m[1] is not None]
    assert len(modules) >= 35  # a wrong walk would find none
    failed = _import_blocked(modules, sorted(ROS_TOPS | {'builtin_interfaces'}), ros=True)
    assert not failed, f'core modules that need ROS, directly or through an import: {failed}'


@pytest.mark.parametrize(('pkg', 'other'), [('hexapod_control', 'hexapod_sim'),
                                            ('hexapod_sim', 'hexapod_control')])  # fmt: skip
def test_control_and_sim_import_with_the_other_blocked(pkg, other):
    modules = [m[1] for m in ALL if m[0] == pkg and m[1] is not None and not _entry_point(m[3])]
    failed = _import_blocked(modules, [other], ros=False)
    assert not failed, f'{pkg} modules that need {other}: {failed}'


# --- package.xml ----------------------------------------------------------------------------

PYTHON_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'pinocchio': 'pinocchio',
    'numba': 'pip:numba',
    'ruckig': 'pip:ruckig',
    'mcap': 'pip:mcap',
    'mcap_ros2': 'pip:mcap-ros2-support',
    'foxglove': 'pip:foxglove-sdk',
}


def _declared(pkg: str) -> set[str]:
    text = (ROOT / 'src' / pkg / 'package.xml').read_text()
    tree = ET.fromstring(text)
    declared = {e.text.strip() for e in tree.iter('exec_depend')}
    for comment in re.findall(r'<!--(.*?)-->', text, re.S):
        m = re.search(r'pip:\s*([^\n]*)', comment)
        if m:
            declared |= {f'pip:{x}' for x in m.group(1).split()}
    return declared


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_declares_what_the_package_imports(pkg):
    needed = set()
    for _, path, rel in _modules(pkg):
        for module in _imports(path):
            top = module.split('.')[0]
            if top in sys.stdlib_module_names or top == pkg:
                continue
            if top == 'hexapod_sim' and _entry_point(rel):
                continue  # the whole-graph entry points start the plant when it is installed
            needed.add(PYTHON_KEYS.get(top, top))
    declared = _declared(pkg)
    assert needed == declared, (
        f'{pkg}/package.xml: missing {sorted(needed - declared)}, '
        f'declared but not imported {sorted(declared - needed)}'
    )


def test_every_package_has_the_ament_python_layout():
    for pkg in PACKAGES:
        root = ROOT / 'src' / pkg
        for rel in (
            'package.xml',
            'setup.py',
            'setup.cfg',
            f'resource/{pkg}',
            f'{pkg}/__init__.py',
        ):
            assert (root / rel).is_file(), f'{pkg}: missing {rel}'
        cfg = (root / 'setup.cfg').read_text()
        assert f'$base/lib/{pkg}' in cfg, f'{pkg}: setup.cfg must install scripts to lib/{pkg}'


# --- one set of compiled primitives ---------------------------------------------------------

PRIMITIVES = ('hexapod_kinematics', 'hexapod_kinematics/primitives.py')
PRIMITIVE_NAME = re.compile(
    r'exp_so3|exp_left|(^|_)exp$|rodrigues|log_so3|log_of|(^|_)log$|cross|(^|_)lu(_|$)|solve6'
    r'|solve_transposed|(^|_)(back|forward)_subst|quaternion|jacobian_row|jinv_row'
    r'|check_rotation|rotation_check|is_rotation|solve_complex'
)
"""Names of the primitives' formulas (exp/log SO(3), cross, J⁻¹ row, 6x6 LU and solves,
quaternion <-> matrix, rotation check, the complex n x n solve): taken by
``hexapod_kinematics.primitives`` alone."""


def _is_njit(decorator: ast.expr) -> bool:
    target = decorator.func if isinstance(decorator, ast.Call) else decorator
    name = target.attr if isinstance(target, ast.Attribute) else getattr(target, 'id', '')
    return name in ('njit', 'jit')


def _compiled_functions():
    """(id, function node) of every numba-compiled function outside primitives.py."""
    for pkg, _, path, rel in ALL:
        if (pkg, rel) == PRIMITIVES:
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.FunctionDef) and any(map(_is_njit, node.decorator_list)):
                yield f'{pkg}/{rel}::{node.name}', node


def _atom(node: ast.expr) -> bool:
    return isinstance(node, (ast.Name, ast.Subscript, ast.Attribute, ast.Constant))


def _cross_product(fn: ast.FunctionDef) -> str | None:
    """A cross product written out (also the cofactors of a 3x3 determinant, and the CB × n of a
    J⁻¹ row): three differences a_i b_j − a_j b_i over six operands, each used by two of them."""
    terms = []
    for node in ast.walk(fn):
        if (
            isinstance(node, ast.BinOp)
            and isinstance(node.op, ast.Sub)
            and all(
                isinstance(m, ast.BinOp) and isinstance(m.op, ast.Mult) and _atom(m.left)
                and _atom(m.right)
                for m in (node.left, node.right)
            )
        ):  # fmt: skip
            ops = [ast.dump(x) for m in (node.left, node.right) for x in (m.left, m.right)]
            if len(set(ops)) == 4:
                terms.append((frozenset(ops), node))
    for i, (a, na) in enumerate(terms):
        for j in range(i + 1, len(terms)):
            b = terms[j][0]
            if len(a & b) != 2:
                continue
            for c, _ in terms[j + 1 :]:
                union = a | b | c
                if len(union) == 6 and all(sum(x in t for t in (a, b, c)) == 2 for x in union):
                    return f'a cross product written out at line {na.lineno}: {ast.unparse(na)}'
    return None


def _rodrigues(fn: ast.FunctionDef) -> str | None:
    """sin θ and cos θ of the same θ: the exponential map (Rodrigues' a and b)."""
    seen: dict[str, set[str]] = {}
    for node in ast.walk(fn):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ('sin', 'cos')
            and node.args
        ):
            seen.setdefault(ast.dump(node.args[0]), set()).add(node.func.attr)
    for arg, calls in seen.items():
        if calls == {'sin', 'cos'}:
            return f'sin and cos of one angle ({ast.unparse(ast.parse(arg, mode="eval"))}…)'
    return None


def _vee(fn: ast.FunctionDef) -> str | None:
    """M[2, 1] − M[1, 2], M[0, 2] − M[2, 0], M[1, 0] − M[0, 1] of one matrix: a logarithm or a
    quaternion of a rotation matrix."""
    found: dict[str, set[tuple]] = {}
    for node in ast.walk(fn):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Sub):
            sides = []
            for side in (node.left, node.right):
                if isinstance(side, ast.Subscript) and isinstance(side.slice, ast.Tuple):
                    idx = side.slice.elts
                    if all(isinstance(e, ast.Constant) for e in idx) and len(idx) == 2:
                        sides.append((ast.unparse(side.value), idx[0].value, idx[1].value))
            if len(sides) == 2 and sides[0][0] == sides[1][0] and sides[0][1:] == sides[1][:0:-1]:
                found.setdefault(sides[0][0], set()).add(frozenset(sides[0][1:]))
    for matrix, pairs in found.items():
        if pairs >= {frozenset((2, 1)), frozenset((0, 2)), frozenset((1, 0))}:
            return f'the vee of {matrix} (a log map or a quaternion of a matrix)'
    return None


def _substitution(fn: ast.FunctionDef) -> str | None:
    """x −= a[..] · b[..] two loops deep: a Gaussian elimination or a triangular solve."""

    def walk(node, depth):
        for child in ast.iter_child_nodes(node):
            d = depth + isinstance(child, (ast.For, ast.While))
            if (
                d >= 2
                and isinstance(child, ast.AugAssign)
                and isinstance(child.op, ast.Sub)
                and isinstance(child.value, ast.BinOp)
                and isinstance(child.value.op, ast.Mult)
                and _atom(child.value.left)
                and _atom(child.value.right)
                and isinstance(child.value.right, ast.Subscript)
            ):
                return f'an elimination step at line {child.lineno}: {ast.unparse(child)}'
            found = walk(child, d)
            if found:
                return found
        return None

    return walk(fn, 0)


FINGERPRINTS = (_cross_product, _rodrigues, _vee, _substitution)
COMPILED = list(_compiled_functions())


def test_compiled_kernels_are_found():
    names = {name.split('::')[1] for name, _ in COMPILED}
    assert {'dk_solve', 'evaluate_pose', 'kinematics', 'servo', 'rk4_finish'} <= names


@pytest.mark.parametrize(('name', 'fn'), [pytest.param(n, f, id=n) for n, f in COMPILED])
def test_compiled_kernels_take_their_primitives_from_the_primitives_module(name, fn):
    """DESIGN.md: one primitive per formula. A kernel calls ``hexapod_kinematics.primitives``
    (numba inlines it) instead of naming or writing its own exp/log map, cross product, J⁻¹ row,
    6x6 LU or solve, quaternion conversion or rotation check."""
    assert not PRIMITIVE_NAME.search(fn.name), (
        f'{name} is named like a primitive: put it in hexapod_kinematics/primitives.py'
    )
    for fingerprint in FINGERPRINTS:
        found = fingerprint(fn)
        assert found is None, f'{name}: {found}; call hexapod_kinematics.primitives instead'


def test_the_fingerprints_recognise_every_primitive():
    """The check could fail: each primitive's own body is caught by one of the fingerprints."""
    path = ROOT / 'src' / PRIMITIVES[0] / PRIMITIVES[1]
    tree = ast.parse(path.read_text())
    bodies = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    caught = {name: [f.__name__ for f in FINGERPRINTS if f(fn)] for name, fn in bodies.items()}
    for name in ('cross', 'exp_so3', 'log_so3', 'quaternion_from_matrix', 'check_rotation',
                 'lu_factor6', '_lu_forward6', '_lu_backward6', 'lu_solve6_transposed',
                 'lu_inverse6'):  # fmt: skip
        assert caught[name], f'no fingerprint recognises primitives.{name}'
    for name in bodies:
        assert (
            PRIMITIVE_NAME.search(name)
            or name.startswith('_')
            or name in ('inverse_jacobian_row', 'rotate_column')
        ), f'primitives.{name}: not covered by PRIMITIVE_NAME'


# --- the documented layout ------------------------------------------------------------------


def _code_block_after(text: str, heading: str) -> str:
    m = re.search(rf'^#+ {re.escape(heading)}\b[^\n]*$.*?^```\n(.*?)^```', text, re.S | re.M)
    assert m, f'no code block under "{heading}"'
    return m.group(1)


def _subpackages(pkg: str) -> set[str]:
    base = ROOT / 'src' / pkg / pkg
    return {p.name for p in base.iterdir() if p.is_dir() and (p / '__init__.py').is_file()}


def _node_modules(pkg: str) -> set[str]:
    base = ROOT / 'src' / pkg / pkg / 'nodes'
    return {p.stem for p in base.glob('*.py') if p.stem != '__init__'}


def _entries(block: str) -> dict[str, str]:
    """First-column path -> the text of its entry (continuation lines included)."""
    entries: dict[str, str] = {}
    current = None
    for line in block.splitlines():
        if line and not line[0].isspace():
            current = line.split()[0]
            entries[current] = line[len(current) :]
        elif current is not None:
            entries[current] += ' ' + line.strip()
    return entries


def _check_layout(block: str, where: str, complete: bool, unlisted_nodes=frozenset()) -> None:
    """Every listed path exists, every ``name/`` a package entry mentions is a subpackage, its
    node list is its ``nodes/`` (but for ``unlisted_nodes``); ``complete``: every subpackage is
    mentioned too."""
    entries = _entries(block)
    for path, text in entries.items():
        assert (ROOT / path.rstrip('/')).exists(), f'{where} lists {path}, not in the tree'
        pkg = path.rstrip('/').removeprefix('src/')
        if pkg not in PACKAGES:
            continue
        mentioned = set(re.findall(r'\b([a-z_]+)/', text)) | (
            {'nodes'} if 'nodes:' in text else set()
        )
        for sub in _subpackages(pkg) if complete else ():
            assert sub in mentioned, f'{where}: {pkg}/{sub}/ exists but is not in the layout'
        for sub in mentioned - {'launch'}:
            assert sub in _subpackages(pkg), f'{where}: {pkg} lists {sub}/, not in the tree'
        nodes = re.search(r'nodes[:/]\s*\(?([a-z_, ]+)', text)
        assert nodes, f'{where}: {pkg} names no nodes'
        listed = {n.strip() for n in nodes.group(1).split(',') if n.strip()}
        assert listed <= _node_modules(pkg) | {'cli'}, (where, pkg, listed)
        unlisted = _node_modules(pkg) - {'cli'} - set(unlisted_nodes)
        assert unlisted <= listed, (where, pkg, _node_modules(pkg), listed)
    for pkg in PACKAGES:
        assert f'src/{pkg}' in {p.rstrip('/') for p in entries}, f'{where} leaves out {pkg}'


def test_readme_layout_agrees_with_the_tree():
    _check_layout(
        _code_block_after((ROOT / 'README.md').read_text(), 'Layout'), 'README.md', complete=True
    )


@pytest.mark.skipif(not DESIGN.is_file(), reason='../shared/DESIGN.md is not beside this clone')
def test_design_layout_agrees_with_the_tree():
    # DESIGN.md's node lists predate the graph's optional extras (the live view, which it
    # describes under "Logs (MCAP)"); the README lists every node.
    from hexapod_control.graph import EXTRAS

    _check_layout(
        _code_block_after(DESIGN.read_text(), 'Layout'),
        'DESIGN.md',
        complete=False,
        unlisted_nodes=EXTRAS,
    )
