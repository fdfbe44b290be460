"""YAML input that cannot exhaust the machine or hide a mistake.

`load_yaml(text, source)` is `yaml.safe_load` with four guards, each an
`InputError` naming the key path where it applies:

- nesting deeper than `MAX_DEPTH` levels;
- more than `MAX_NODES` values once aliases are expanded ("billion laughs":
  the node graph is small, the expanded document is not);
- a key given twice in one mapping (PyYAML keeps the last one silently);
- values no task file needs and no consumer handles: non-finite numbers,
  integers beyond `MAX_INT`, strings with control characters or longer than
  `MAX_STRING` characters.
"""

from __future__ import annotations

import math
from typing import Any

import yaml

from planner.errors import InputError, shown

MAX_DEPTH = 50
MAX_NODES = 100_000
MAX_STRING = 20_000
MAX_INT = 2**53  # integers beyond are not exact as floats
MAX_BYTES = 1_000_000  # about 10,000 waypoints


class _PyLoader(yaml.SafeLoader):
    """SafeLoader whose (recursive) composer stops at `MAX_DEPTH` levels (no libyaml)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise InputError(f"nested more than {MAX_DEPTH} levels deep (line {mark.line + 1})")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


# libyaml's parser, where present (faster; its own nesting limit is 1000 levels)
_Loader: Any = getattr(yaml, "CSafeLoader", None) or _PyLoader


def _key_text(node: yaml.Node) -> str:
    return str(node.value) if isinstance(node, yaml.ScalarNode) else "<complex key>"


def _check_graph(root: yaml.Node) -> None:
    """Expanded size and duplicate keys, walking each distinct node once."""
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[yaml.Node, str, bool, int]] = [(root, "", False, 0)]
    while stack:
        node, where, done, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise InputError(f"nested more than {MAX_DEPTH} levels deep", field=_top(where))
        if id(node) in sizes and not done:
            continue
        if id(node) in open_nodes and not done:  # reached from inside itself
            raise InputError("a YAML alias refers to a value that contains it", field=where or None)
        if isinstance(node, yaml.ScalarNode):
            sizes[id(node)] = 1
            continue
        children = ([v for pair in node.value for v in pair] if isinstance(node, yaml.MappingNode)
                    else list(node.value))
        if done:
            open_nodes.discard(id(node))
            sizes[id(node)] = 1 + sum(sizes[id(c)] for c in children)
            if sizes[id(node)] > MAX_NODES:
                raise InputError(f"the document expands to more than {MAX_NODES} values (YAML aliases?)",
                                 field=_top(where))
            continue
        open_nodes.add(id(node))
        stack.append((node, where, True, depth))
        if isinstance(node, yaml.MappingNode):
            seen: dict[str, int] = {}
            for k, v in node.value:
                key = _key_text(k)
                if key in seen and key != "<<":
                    raise InputError(f"key {shown(key)} is given twice (lines {seen[key] + 1} and "
                                     f"{k.start_mark.line + 1}); keep one", field=_join(where, key))
                seen[key] = k.start_mark.line
                stack.append((k, where, False, depth + 1))
                stack.append((v, _join(where, key), False, depth + 1))
        else:
            stack.extend((c, f"{where}[{i}]", False, depth + 1) for i, c in enumerate(children))


def _top(where: str) -> str | None:
    """The top-level key of a key path (a deep path is no help in a message)."""
    return where.split("[")[0].split(".")[0] or None


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def check_values(data: Any, where: str = "") -> None:
    """Values that are never valid in a task file (iterative: the data may be deep)."""
    stack = [(data, where)]
    seen: set[int] = set()
    while stack:
        v, at = stack.pop()
        if isinstance(v, (dict, list)):
            if id(v) in seen:  # an alias: checked once
                continue
            seen.add(id(v))
            items = v.items() if isinstance(v, dict) else enumerate(v)
            for k, x in items:
                stack.append((x, f"{at}[{k}]" if isinstance(v, list) else _join(at, str(k))))
        elif isinstance(v, float) and not math.isfinite(v):
            raise InputError(f"must be a finite number, got {v}", field=at or None)
        elif isinstance(v, int) and not isinstance(v, bool) and abs(v) > MAX_INT:
            raise InputError(f"integer {shown(v, 60)} is too large (at most {MAX_INT:.3g})", field=at or None)
        elif isinstance(v, str):
            if len(v) > MAX_STRING:
                raise InputError(f"text of {len(v)} characters is too long (at most {MAX_STRING})", field=at or None)
            if any(ord(c) < 32 and c not in "\t\n\r" or c == "\x7f" for c in v):
                raise InputError(f"text {shown(v)} contains control characters", field=at or None)


def load_yaml(text: str, source: str = "task file") -> Any:
    """Parse one YAML document with the guards above; `source` names it in messages."""
    if len(text) > MAX_BYTES:
        raise InputError(f"{source} has {len(text)} characters; a task file has at most {MAX_BYTES}", field=source)
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_graph(node)
        data = loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise InputError(f"invalid YAML{where}: {exc.problem}", field=source) from None
    except yaml.YAMLError as exc:
        raise InputError(f"invalid YAML: {shown(str(exc))}", field=source) from None
    except RecursionError:
        raise InputError(f"nested more than {MAX_DEPTH} levels deep", field=source) from None
    except InputError as exc:
        exc.field = exc.field or source
        raise
    finally:
        loader.dispose()
    check_values(data)
    return data
