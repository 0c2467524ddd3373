"""A resolved preset as YAML with each field's help: the docstring written under the field in its
frozen dataclass (``takead config show``), so the help a config class carries reaches the user."""

from __future__ import annotations

import ast
import inspect
import textwrap
from dataclasses import fields, is_dataclass
from functools import cache

import yaml

from takead.validation import describe


@cache
def field_docs(cls: type) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass: the string literal right after each field's annotation
    (the base dataclasses' fields included)."""
    docs = {}
    for base in cls.__bases__:
        if is_dataclass(base):
            docs.update(field_docs(base))
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = next(n for n in tree.body if isinstance(n, ast.ClassDef)).body
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr) \
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _scalar(value) -> str:
    if isinstance(value, tuple):
        value = list(value)
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix("\n...").strip()


def to_yaml(cfg, indent: int = 0) -> str:
    """``cfg`` (a dataclass) as YAML, nested dataclasses as sections, each field's help (its
    docstring; a section's class docstring) as comments above it."""
    pad, lines = "  " * indent, []
    docs = field_docs(type(cfg))
    derived = getattr(type(cfg), "DERIVED", ())  # fields a preset does not set (the model's input sizes)
    if derived:
        lines.append(f"{pad}# {', '.join(derived)}: from the observation")
    for f in fields(cfg):
        if f.name in derived:
            continue
        value = getattr(cfg, f.name)
        doc = docs.get(f.name) or (inspect.getdoc(type(value)) if is_dataclass(value) else None)
        rule = "" if is_dataclass(value) else describe(type(cfg), f.name)
        doc = " ".join(x for x in (doc, f"({rule})" if rule else "") if x)
        if doc:
            lines += [f"{pad}# {line}" for line in textwrap.wrap(" ".join(doc.split()), 100 - len(pad))]
        if is_dataclass(value):
            lines += [f"{pad}{f.name}:", to_yaml(value, indent + 1)]
        else:
            lines.append(f"{pad}{f.name}: {_scalar(value)}")
    return "\n".join(lines)
