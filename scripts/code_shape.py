#!/usr/bin/env python3
"""The shape of the code under src/ (issue 26): function lengths,
`too_many_arguments` allowances, `Result<_, String>` outside main.rs, and
import cycles between the files of one folder or between top-level modules.

    python3 scripts/code_shape.py            # report
    python3 scripts/code_shape.py --check    # and exit 1 when a rule is broken

A function's length is counted from its `fn` line to its closing brace;
`#[cfg(test)]` modules are left out (tests may be long). The parse is a brace
count that skips strings, chars and comments: enough for rustfmt'd code.
"""
import argparse
import re
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "src"
MAX_LINES = 100


def strip_code(text):
    """The text with string and char literals and comments blanked (same
    length, newlines kept), so braces and keywords can be counted."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:i + 10]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'r(#*)"', text[i:])
            close = '"' + m.group(1)
            j = text.find(close, i + len(m.group(0)))
            j = n if j < 0 else j + len(close)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "'":
            # a char literal ('a', '\n', '\u{..}') or a lifetime ('a)
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", text[i:])
            if m:
                out.append(" " * len(m.group(0)))
                i += len(m.group(0))
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def test_module_ranges(code):
    """Line ranges (0-based, inclusive) of `#[cfg(test)]` items."""
    lines = code.split("\n")
    ranges = []
    for k, line in enumerate(lines):
        if line.strip().startswith("#[cfg(test)]"):
            end = block_end(lines, k)
            if end is not None:
                ranges.append((k, end))
    return ranges


def block_end(lines, start):
    depth, opened = 0, False
    for k in range(start, len(lines)):
        for ch in lines[k]:
            if ch == "{":
                depth, opened = depth + 1, True
            elif ch == "}":
                depth -= 1
                if opened and depth == 0:
                    return k
        if not opened and lines[k].rstrip().endswith(";"):
            return k
    return None


FN = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern\s+\"[^\"]*\"\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)")


def functions(path):
    text = path.read_text()
    code = strip_code(text)
    lines = code.split("\n")
    skip = test_module_ranges(code)
    out = []
    for k, line in enumerate(lines):
        if any(a <= k <= b for a, b in skip):
            continue
        m = FN.match(line)
        if not m:
            continue
        end = block_end(lines, k)
        if end is None or lines[end].rstrip().endswith(";") and "{" not in "".join(lines[k:end + 1]):
            continue  # a declaration without a body
        out.append((m.group(7), k + 1, end - k + 1))
    return out


def module_of(path):
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "mod":
        parts = parts[:-1]
    return parts


def imports(path):
    """Module paths (`crate::a::b`, `super::x`) a file names, resolved to
    lists of crate-level names."""
    code = strip_code(path.read_text())
    skip = test_module_ranges(code)
    lines = code.split("\n")
    kept = "\n".join(l for k, l in enumerate(lines) if not any(a <= k <= b for a, b in skip))
    me = module_of(path)
    # the module a `super::` is relative to: a mod.rs file is its folder's module
    here = me if path.name != "mod.rs" else me
    found = set()
    for m in re.finditer(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)", kept):
        head, rest = m.group(1), [p for p in m.group(2).split("::") if p]
        if head == "crate":
            target = rest
        elif head == "super":
            target = here[:-1] + rest
        else:
            target = here + rest
        found.add(tuple(target))
    # `use crate::a::{b, c}` groups
    for m in re.finditer(r"\b(crate|super)((?:::[A-Za-z_][A-Za-z0-9_]*)*)::\{([^}]*)\}", kept):
        head = m.group(1)
        base = [p for p in m.group(2).split("::") if p]
        base = base if head == "crate" else here[:-1] + base
        for item in m.group(3).split(","):
            item = item.strip().split("::")[0].split(" ")[0]
            if re.match(r"^[A-Za-z_]\w*$", item):
                found.add(tuple(base + [item]))
    return found


def reexports(files):
    """Names a folder module (mod.rs, lib.rs) re-exports with `pub use`, as
    {module: {name: the module path the name comes from}}, so that
    `super::PoseProblem` counts as a use of the file that defines it."""
    out = {}
    for p in files:
        if p.name not in ("mod.rs", "lib.rs"):
            continue
        me = tuple(module_of(p)) if p.name == "mod.rs" else ()
        code = strip_code(p.read_text())
        names = {}
        for m in re.finditer(r"\bpub\s+use\s+([A-Za-z_][\w:]*?)::(?:\{([^}]*)\}|([A-Za-z_]\w*))\s*;", code, re.S):
            base = [x for x in m.group(1).split("::") if x]
            if base and base[0] == "crate":
                base = base[1:]
            elif base and base[0] == "super":
                base = list(me[:-1]) + base[1:]
            elif base and base[0] == "self":
                base = list(me) + base[1:]
            else:
                base = list(me) + base
            items = m.group(2).split(",") if m.group(2) else [m.group(3)]
            for item in items:
                item = item.strip()
                if not item:
                    continue
                parts = [x.strip() for x in item.split("::")]
                name = parts[-1].split(" as ")[-1].strip()
                names[name] = tuple(base + [x.split(" as ")[0].strip() for x in parts[:-1]])
        out[me] = names
    return out


def cycles(graph):
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, comps = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            visit(v)
    return comps


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="exit 1 when a rule is broken")
    ap.add_argument("--top", type=int, default=10, help="how many of the longest functions to list")
    args = ap.parse_args()

    files = sorted(SRC.rglob("*.rs"))
    modules = {tuple(module_of(p)): p for p in files}
    broken = []

    fns = [(n, p.relative_to(ROOT), line, length) for p in files for (n, line, length) in functions(p)]
    fns.sort(key=lambda f: -f[3])
    print(f"functions: {len(fns)}; over 60 lines: {sum(f[3] > 60 for f in fns)}; over {MAX_LINES}: {sum(f[3] > MAX_LINES for f in fns)}")
    print(f"the {args.top} longest:")
    for n, p, line, length in fns[: args.top]:
        print(f"  {length:4d}  {p}:{line}  {n}")
    for n, p, line, length in fns:
        if length > MAX_LINES:
            broken.append(f"{p}:{line}: fn {n} is {length} lines (at most {MAX_LINES})")

    for p in files:
        rel = p.relative_to(ROOT)
        code = strip_code(p.read_text())
        skip = test_module_ranges(code)
        for k, line in enumerate(code.split("\n")):
            if any(a <= k <= b for a, b in skip):
                continue
            if "too_many_arguments" in line:
                broken.append(f"{rel}:{k + 1}: allow(clippy::too_many_arguments)")
            if rel.name != "main.rs" and re.search(r"Result<[^;{]*,\s*String\s*>", line):
                broken.append(f"{rel}:{k + 1}: Result<_, String> outside main.rs")

    # the import graph between files: each named path resolved to the
    # longest prefix that is a module file
    graph = defaultdict(set)
    exported = reexports(files)
    for p in files:
        me = tuple(module_of(p))
        for target in imports(p):
            for cut in range(len(target), 0, -1):
                if target[:cut] in modules:
                    dep = target[:cut]
                    break
            else:
                continue
            # a name a folder module re-exports: the file that defines it
            if cut < len(target) and target[cut] in exported.get(dep, {}):
                src = exported[dep][target[cut]]
                for c2 in range(len(src), 0, -1):
                    if src[:c2] in modules:
                        dep = src[:c2]
                        break
            if dep != me and dep[: len(me)] != me and me[: len(dep)] != dep:
                graph[me].add(dep)
    # between files of one folder
    by_folder = defaultdict(lambda: defaultdict(set))
    for a, deps in graph.items():
        for b in deps:
            if len(a) == len(b) and a[:-1] == b[:-1]:
                by_folder[a[:-1]][a].add(b)
    for folder, g in by_folder.items():
        for comp in cycles(g):
            broken.append("import cycle in src/" + "/".join(folder) + ": " + " <-> ".join("::".join(c) for c in comp))
    # between top-level modules
    top = defaultdict(set)
    for a, deps in graph.items():
        for b in deps:
            if a and b and a[0] != b[0]:
                top[a[0]].add(b[0])
    for comp in cycles(top):
        broken.append("import cycle between top-level modules: " + " <-> ".join(comp))

    for b in broken:
        print(b)
    print(f"{len(broken)} rule(s) broken" if broken else "every rule kept")
    if args.check and broken:
        sys.exit(1)


if __name__ == "__main__":
    main()
