#!/usr/bin/env python3
"""The dependency rules of ARCHITECTURE.md, checked: every `crate::X` path in a folder of src/
(code, not comments) must name a module that the folder's "may import" column lists, and
clap (a command-line matter) may be derived only in src/cli/ and src/main.rs.

Usage: python3 tools/check_imports.py   (exit 1 and one line per crossing when a rule is broken)
"""
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
SRC = ROOT / "src"


def table():
    """{module: set of modules it may import, or None for everything}."""
    rules = {}
    for line in (ROOT / "ARCHITECTURE.md").read_text().splitlines():
        m = re.match(r"\| `src/([a-z_]+)(?:/|\.rs)` \|.*\| ([^|]+) \|\s*$", line)
        if not m:
            continue
        module, allowed = m.group(1), m.group(2).strip()
        if allowed.startswith("everything"):
            rules[module] = None
        elif allowed.startswith("nothing"):
            rules[module] = set()
        else:
            # "protocol, board (why), noise" -> the leading word of each item
            rules[module] = {re.match(r"\s*([a-z_]+)", item).group(1) for item in allowed.split(",")
                             if re.match(r"\s*([a-z_]+)", item)}
    return rules


def code_lines(path):
    """(line number, text) of the code: comments and doc comments left out."""
    for n, line in enumerate(path.read_text().splitlines(), 1):
        code = line.split("//", 1)[0]
        if code.strip():
            yield n, code


def main():
    rules = table()
    if not rules:
        sys.exit("check_imports: no table found in ARCHITECTURE.md")
    crossings = []
    for path in sorted(SRC.rglob("*.rs")):
        rel = path.relative_to(SRC)
        module = rel.parts[0].removesuffix(".rs")
        if module in ("lib", "main"):
            continue
        if module not in rules:
            crossings.append(f"{rel}: module {module} has no row in ARCHITECTURE.md's table")
            continue
        allowed = rules[module]
        for n, code in code_lines(path):
            if module != "cli" and re.search(r"\bclap::", code):
                crossings.append(f"{rel}:{n}: clap outside src/cli/")
            if allowed is None:
                continue
            for target in re.findall(r"\bcrate::([a-z_]+)", code):
                if target != module and target not in allowed:
                    crossings.append(f"{rel}:{n}: {module} imports {target} (may import: "
                                     f"{', '.join(sorted(allowed)) or 'nothing'})")
    for c in crossings:
        print(c)
    if crossings:
        sys.exit(1)
    print(f"check_imports: {len(rules)} folders, every crate:: path within its row")


if __name__ == "__main__":
    main()
