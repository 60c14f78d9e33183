"""The house's layout: no import circle, the kernel's rooms calling down, short files."""

import ast
from pathlib import Path
import re

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / 'ik_node'
ROOMS = PACKAGE / 'core' / 'kernel'
LONGEST_FILE = 800
LONGEST_ROOM = 400


def _modules():
    """Return {dotted module name: path} of every module of ik_node."""
    modules = {}
    for path in PACKAGE.rglob('*.py'):
        parts = path.relative_to(ROOT).with_suffix('').parts
        modules['.'.join(parts[:-1] if parts[-1] == '__init__' else parts)] = path
    return modules


def _imports(modules):
    """
    Return {module: the ik_node modules it imports}, at any depth of its code.

    An import inside a function is counted too: deferring one hides a circle, it does
    not remove it. ``from a.b import c`` is an import of module ``a.b.c`` when there is
    one, else of ``a.b``; a package's import of its parent's names is one of the parent.
    """
    graph = {}
    for name, path in modules.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                edges |= {alias.name for alias in node.names if alias.name in modules}
            elif isinstance(node, ast.ImportFrom) and not node.level:
                base = node.module or ''
                for alias in node.names:
                    module = f'{base}.{alias.name}'
                    edges.add(module if module in modules else base)
        graph[name] = {edge for edge in edges if edge in modules and edge != name}
    return graph


def _circles(graph):
    """Return the strongly connected groups of more than one module (Tarjan)."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in sorted(graph[node]):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return groups


def test_no_import_circle_anywhere_in_the_package():
    graph = _imports(_modules())
    assert graph['ik_node.params'] and graph['ik_node.core.path']  # the walk sees imports
    assert _circles(graph) == []


def test_the_circle_finder_finds_a_circle():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}
    assert _circles(graph) == [['a', 'b', 'c']]


def _room_order():
    """Return the kernel's rooms from the top down, as the package's docstring lists them."""
    doc = ast.get_docstring(ast.parse((ROOMS / '__init__.py').read_text()))
    return re.findall(r'^``(\w+)``\s', doc, flags=re.M)


def test_the_rooms_are_those_on_disk_and_each_calls_only_rooms_below_it():
    order = _room_order()
    on_disk = sorted(path.stem for path in ROOMS.glob('*.py') if path.stem != '__init__')
    assert sorted(order) == on_disk
    graph = _imports(_modules())
    for room in order:
        below = {f'ik_node.core.kernel.{name}' for name in order[order.index(room) + 1:]}
        calls = {edge for edge in graph[f'ik_node.core.kernel.{room}']
                 if edge.startswith('ik_node.core.kernel.')}
        assert calls <= below, f'{room} calls up or sideways: {sorted(calls - below)}'
        outside = {edge for edge in graph[f'ik_node.core.kernel.{room}']
                   if not edge.startswith('ik_node.core.kernel.')}
        assert outside <= {'ik_node.core', 'ik_node.core.kernel_cache', 'ik_node.core.limits'}, \
            f'{room} imports {sorted(outside)}'


def test_each_room_opens_by_saying_what_it_holds_and_which_rooms_it_calls():
    order = _room_order()
    graph = _imports(_modules())
    for room in order:
        doc = ast.get_docstring(ast.parse((ROOMS / f'{room}.py').read_text()))
        said = re.search(r'\bCalls\s(.*?)\.(\s|$)', doc or '', flags=re.S)
        assert said, f'{room} does not say what it calls'
        named = set(re.findall(r'``(\w+)``', said.group(1))) & set(order)
        calls = {edge.rsplit('.', 1)[1] for edge in graph[f'ik_node.core.kernel.{room}']
                 if edge.startswith('ik_node.core.kernel.')}
        assert named == calls, f'{room} says it calls {sorted(named)}, calls {sorted(calls)}'


def test_no_file_is_too_long_to_read():
    lengths = {path.relative_to(ROOT): len(path.read_text().splitlines())
               for path in PACKAGE.rglob('*.py')}
    assert max(lengths.values()) <= LONGEST_FILE, max(lengths, key=lengths.get)
    rooms = {path: length for path, length in lengths.items()
             if path.parent == ROOMS.relative_to(ROOT)}
    assert len(rooms) >= 10 and max(rooms.values()) <= LONGEST_ROOM, rooms
