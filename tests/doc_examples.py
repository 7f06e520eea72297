"""The command examples a user is shown: in the argparse epilogs of every (sub)command and in
the fenced blocks of README.md and docs/*.md, each with where it was found.

An epilog's examples are the paragraph that starts with "example"/"examples": the rest of
its first line and its indented lines that start with `myoarm `, each up to a run of two
spaces (the description column) and split at `&&`. A fenced block's examples are its lines
that start with `myoarm `, `xvfb-run ` or `make `, a trailing `# comment` dropped.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
COMMAND_START = re.compile(r"^(myoarm|xvfb-run|make) ")


@dataclass(frozen=True)
class Example:
    session: str   # examples of one session share a folder and run in order: an epilog, or
                   # one `## ` section of a document
    where: str     # "README.md:38" or "myoarm fit-muscles --help"
    command: str


def _subparsers(parser: argparse.ArgumentParser, prog: str):
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _subparsers(child, f"{prog} {name}")


def _epilog_commands(epilog: str) -> list[str]:
    commands: list[str] = []
    in_example = False
    for line in re.sub(r"\s*\\\n\s*", " ", epilog).splitlines():  # a continued line as one
        if re.match(r"^examples?\b", line, re.IGNORECASE):
            in_example = True
            head = line.split(":", 1)[1] if ":" in line else ""
            lines = [head.strip()]
        elif in_example and line.startswith(" "):
            lines = [line.strip()]
        else:
            in_example = False
            continue
        for text in lines:
            if text.startswith("myoarm "):
                text = re.split(r"\s{2,}", text)[0]
                commands += [part.strip() for part in text.split("&&")]
    return commands


def help_examples() -> list[Example]:
    from myoarm.host.cli.main import build_parser

    found = []
    for prog, parser in _subparsers(build_parser(), "myoarm"):
        for command in _epilog_commands(parser.epilog or ""):
            found.append(Example(f"{prog} --help", f"{prog} --help", command))
    return found


def anchor(heading: str) -> str:
    """A heading's link target as GitHub makes it: "## 6. Find the servos: `myoarm scan`" →
    "6-find-the-servos-myoarm-scan"."""
    text = re.sub(r"[^\w\- ]", "", heading.lstrip("#").strip().lower())
    return text.replace(" ", "-")


def document_examples(path: Path) -> list[Example]:
    """The examples of a document; each `## ` section is a session, named by its link
    ("docs/hardware.md#9-first-run")."""
    found = []
    fenced = False
    name = str(path.relative_to(ROOT))
    session = name
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        text = line.strip()
        if text.startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("## "):
            session = f"{name}#{anchor(line)}"
        elif fenced and COMMAND_START.match(text):
            command = re.split(r"\s+#\s", text, maxsplit=1)[0].strip()
            found.append(Example(session, f"{name}:{number}", command))
    return found


def all_examples() -> list[Example]:
    found = help_examples()
    for path in DOCUMENTS:
        found += document_examples(path)
    return found
