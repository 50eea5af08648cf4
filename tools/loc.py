#!/usr/bin/env python3
"""Lines of Rust code under a directory, test code left out.

    python3 tools/loc.py DIR [--files]

A line counts if anything but white space and comments is on it (strings count as code,
so `"//"` inside one is no comment). Left out: every `#[cfg(test)]` module, inline
(`#[cfg(test)] mod tests { ... }`) or in a file of its own (`#[cfg(test)] mod tests;`:
that file), and every file under a directory named `tests`. Prints the total, or with
`--files` each file's count before it. Standard library only.
"""

import argparse
import os
import re
import sys

CFG_TEST_MOD = re.compile(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*([;{])")


def without_comments(src):
    """`src` with its comments blanked and the insides of its string and char
    literals replaced by `s` (so that neither their braces nor their `//` count),
    every newline kept where it was."""
    out, i, n = [], 0, len(src)

    def blank(text, fill=" "):
        return re.sub(r"[^\n]", fill, text)

    while i < n:
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif src.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(blank(src[i:j]))
            i = j
        elif (raw := re.match(r'b?r(#*)"', src[i:i + 300])) and not (i and (src[i - 1].isalnum() or src[i - 1] == "_")):
            end = '"' + raw.group(1)
            j = src.find(end, i + raw.end())
            j = n if j < 0 else j + len(end)
            out.append(blank(src[i:j], "s"))
            i = j
        elif src[i] == '"':
            j = i + 1
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            j = min(j + 1, n)
            out.append(blank(src[i:j], "s"))
            i = j
        elif src[i] == "'" and (char := re.match(r"'(?:\\.[^']*|[^\\'])'", src[i:i + 12])):
            out.append("s" * char.end())
            i += char.end()
        else:
            out.append(src[i])
            i += 1
    return "".join(out)


def matching_brace(code, start):
    """The index of the `}` that closes the `{` at `start`."""
    depth = 0
    for j in range(start, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code) - 1


def count_file(path, test_files):
    """Code lines of `path` outside its `#[cfg(test)]` modules; adds the files of
    out-of-line test modules it declares to `test_files`."""
    with open(path, encoding="utf-8") as f:
        code = without_comments(f.read())
    test_spans = []
    for m in CFG_TEST_MOD.finditer(code):
        if m.group(2) == "{":
            test_spans.append((m.start(), matching_brace(code, m.end() - 1)))
            continue
        # `mod x;` in foo/mod.rs or lib.rs is foo/x.rs; in foo.rs it is foo/x.rs too.
        folder, stem = os.path.split(path)
        stem = os.path.splitext(stem)[0]
        if stem not in ("mod", "lib", "main"):
            folder = os.path.join(folder, stem)
        for candidate in (os.path.join(folder, m.group(1) + ".rs"),
                          os.path.join(folder, m.group(1), "mod.rs")):
            test_files.add(os.path.normpath(candidate))
    for start, end in test_spans:
        code = code[:start] + re.sub(r"[^\n]", " ", code[start:end + 1]) + code[end + 1:]
    return sum(1 for line in code.split("\n") if line.strip())


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dir")
    p.add_argument("--files", action="store_true", help="print each file's count too")
    a = p.parse_args()
    if not os.path.isdir(a.dir):
        p.error(f"{a.dir}: not a directory")
    paths = []
    for root, dirs, names in os.walk(a.dir):
        dirs[:] = sorted(d for d in dirs if d != "tests")
        paths += sorted(os.path.normpath(os.path.join(root, n)) for n in names if n.endswith(".rs"))
    test_files, counts = set(), {}
    for path in paths:
        counts[path] = count_file(path, test_files)
    total = 0
    for path in paths:
        if path in test_files:
            continue
        total += counts[path]
        if a.files:
            print(f"{counts[path]:6} {path}")
    print(total)
    return 0


if __name__ == "__main__":
    sys.exit(main())
