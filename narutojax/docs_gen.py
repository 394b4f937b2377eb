"""docs/CONFIG.md from the config dataclasses: one table per section, built from the field comments.

Each field of the config sections (``narutojax/config_sections.py``, and ``Config`` in ``narutojax/config.py``) carries its meaning as the ``# comment`` after it; this module
reads those comments from the source (``inspect.getsource`` + ``ast`` + ``tokenize``), takes types and
defaults from the dataclasses themselves, and lists what each preset changes. ``tests/test_docs.py``
checks that the committed page equals ``config_markdown()``.

    python -m narutojax.docs_gen            # rewrite docs/CONFIG.md
    python -m narutojax.docs_gen --check    # exit 1 if docs/CONFIG.md is stale
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import sys
import tokenize
from dataclasses import dataclass
from pathlib import Path

from narutojax import config as C

CONFIG_MD = Path(__file__).resolve().parent.parent / "docs" / "CONFIG.md"


@dataclass(frozen=True)
class FieldDoc:
    """One documented config field: name, annotation as written, default (repr), comment, and what it
    accepts (its declared interval, or its choices joined by " / "; "" when it declares neither)."""

    name: str
    type: str
    default: str
    comment: str
    accepts: str = ""


def _accepts(f: dataclasses.Field) -> str:
    if "range" in f.metadata:
        return f.metadata["range"].text
    if "choices" in f.metadata:
        return " / ".join(repr(c) for c in f.metadata["choices"])
    return ""


def _line_comments(source: str) -> dict[int, str]:
    """Comment text (without ``#``) per 1-based source line."""
    comments = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    return comments


def _default_repr(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return repr(f.default)
    if f.default_factory is not dataclasses.MISSING:
        factory = f.default_factory
        return f"{factory.__name__}()" if dataclasses.is_dataclass(factory) else repr(factory())
    return ""


def field_docs(cls) -> list[FieldDoc]:
    """The fields of a config dataclass, in source order, with their trailing comments.

    cls: a dataclass defined in ``narutojax.config`` -> [FieldDoc]; a field without a comment gets
    ``comment=""``.
    """
    source = inspect.getsource(cls)
    comments = _line_comments(source)
    class_node = ast.parse(source).body[0]
    if not isinstance(class_node, ast.ClassDef):
        raise ValueError(f"docs_gen: the source of {cls.__name__} does not start with its class statement")
    written = {}
    for node in class_node.body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            written[node.target.id] = (ast.get_source_segment(source, node.annotation), comments.get(node.end_lineno, ""))
    docs = []
    for f in dataclasses.fields(cls):
        annotation, comment = written.get(f.name, (str(f.type), ""))
        docs.append(FieldDoc(name=f.name, type=annotation, default=_default_repr(f), comment=comment, accepts=_accepts(f)))
    return docs


def sections() -> list[tuple[str, type, str]]:
    """The sections of ``Config`` in order: (field name, dataclass, comment). -> [(str, type, str)]."""
    out = []
    for doc, f in zip(field_docs(C.Config), dataclasses.fields(C.Config)):
        factory = f.default_factory
        if factory is not dataclasses.MISSING and dataclasses.is_dataclass(factory):
            out.append((f.name, factory, doc.comment))
    return out


def _flatten(cfg, prefix: str = "") -> dict[str, object]:
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out.update(_flatten(value, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = value
    return out


def preset_differences(preset: C.Config, base: C.Config | None = None) -> list[tuple[str, object, object]]:
    """Leaf fields where ``preset`` differs from ``base`` (default: ``Config()``).

    -> [(dotted name, preset value, base value)] in field order.
    """
    ours, theirs = _flatten(preset), _flatten(base or C.Config())
    return [(key, ours[key], theirs[key]) for key in ours if ours[key] != theirs[key]]


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;").replace("\n", " ")


def _code(value: str) -> str:
    return f"`{value}`" if value else ""


# preset name -> (how it is called in the docs, a Config built from it)
def _presets() -> list[tuple[str, C.Config, str]]:
    return [
        ("demo()", C.demo(), inspect.getdoc(C.demo) or ""),
        ("debug()", C.debug(), inspect.getdoc(C.debug) or ""),
        ('replica("office0")', C.replica("office0"), inspect.getdoc(C.replica) or ""),
        ('mp3d("<id>")', C.mp3d("<id>"), inspect.getdoc(C.mp3d) or ""),
    ]


def config_markdown() -> str:
    """docs/CONFIG.md: a field | type | default | meaning table per section, then the presets. -> str."""
    lines = [
        "# Configuration",
        "",
        "<!-- Generated by `python -m narutojax.docs_gen` from the field comments in narutojax/config_sections.py and narutojax/config.py; do not edit by hand. -->",
        "",
        "A run is configured by one frozen `narutojax.config.Config` with one section per component. Defaults follow",
        "the SPEC (the paper's Replica protocol). Every field can be changed:",
        "",
        "- on the command line: `--set section.field=value` (repeatable), e.g. `--set camera.downsample=4`,",
        "  `--set 'scene.bound=[[0,7],[0,4],[0,3]]'`;",
        "- in Python: `narutojax.config.override(cfg, [\"mapping.n_rays=1024\"])` or `dataclasses.replace`;",
        "- from JSON: each run folder holds its `config.json` (`config.save` / `config.load`; unknown keys are errors).",
        "",
        "Each numeric field declares the interval it accepts and each string field with fixed options its choices (the",
        "range column; `[` / `]` closed, `(` / `)` open). A section checks them whenever it is built, `dataclasses.replace`",
        "and `--set` included, and refuses a value outside with one line naming the field, the value and the range.",
        "",
        "Components receive only their section (`make_mapper(cfg.mapping, cfg.camera, bound)`, the planner",
        "`cfg.planning`); nothing reads a global config. Configs are hashable, so a whole section can be a static",
        "argument of a jitted function. The fields marked *(traced)* (`config.TRACED_FIELDS`) enter the compiled",
        "loop as data instead: runs that differ only in them share one compilation (docs/ARCHITECTURE.md, Traced settings).",
        "",
        "## Sections",
        "",
        "| section | class | what |",
        "| --- | --- | --- |",
    ]
    for name, cls, comment in sections():
        lines.append(f"| [`{name}`](#{name}-{cls.__name__.lower()}) | `{cls.__name__}` | {_cell(comment)} |")
    top = [d for d in field_docs(C.Config) if d.name not in {s[0] for s in sections()}]
    if top:
        lines += ["", "Top-level fields of `Config`:", "", "| field | type | default | meaning |", "| --- | --- | --- | --- |"]
        lines += [f"| `{d.name}` | {_code(d.type)} | {_code(d.default)} | {_cell(d.comment)} |" for d in top]
    for name, cls, comment in sections():
        lines += ["", f"## {name} ({cls.__name__})", "", f"{comment[:1].upper()}{comment[1:]}.", ""]
        lines += ["| field | type | default | range | meaning |", "| --- | --- | --- | --- | --- |"]
        traced = set(C.TRACED_FIELDS.get(name, ()))
        lines += [
            f"| `{d.name}` | {_code(d.type)} | {_code(d.default)} | {_code(_cell(d.accepts))} | {'*(traced)* ' if d.name in traced else ''}{_cell(d.comment)} |"
            for d in field_docs(cls)
        ]
    lines += [
        "",
        "## Presets",
        "",
        "`narutojax.config.PRESETS` maps a name to its function; the CLI's `--preset` picks one. Each table lists the",
        "fields that differ from `Config()` (the defaults above).",
    ]
    for call, cfg, doc in _presets():
        lines += ["", f"### `{call}`", "", doc, "", "| field | preset | default |", "| --- | --- | --- |"]
        lines += [f"| `{key}` | `{value!r}` | `{base!r}` |" for key, value, base in preset_differences(cfg)]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """Write docs/CONFIG.md (``--check``: only compare, exit 1 if stale). -> exit code."""
    argv = sys.argv[1:] if argv is None else argv
    text = config_markdown()
    if "--check" in argv:
        current = CONFIG_MD.read_text() if CONFIG_MD.is_file() else ""
        if current != text:
            print(f"{CONFIG_MD} is stale; run python -m narutojax.docs_gen", file=sys.stderr)
            return 1
        return 0
    CONFIG_MD.parent.mkdir(parents=True, exist_ok=True)
    CONFIG_MD.write_text(text)
    print(f"wrote {CONFIG_MD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
