#!/usr/bin/env python3
"""Functions longer than 80 lines in src/, tests/ and benches/ (the house
rule: a function short enough to read whole).

    python3 tools/fn_lengths.py [LIMIT]    # lists them; exits 1 if any

A function runs from its `fn` line to the closing brace at the same
indentation (the code is rustfmt-formatted), both counted.
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FN = re.compile(r'^(\s*)(?:pub(?:\([\w:]+\))? )?(?:const )?(?:async )?(?:unsafe )?(?:extern "C" )?fn (\w+)')


def long_functions(path, limit):
    lines = path.read_text().splitlines()
    out = []
    for i, line in enumerate(lines):
        m = FN.match(line)
        if not m or line.rstrip().endswith(";"):
            continue
        indent = m.group(1)
        for j in range(i, len(lines)):
            if lines[j] == indent + "}" or (j == i and line.rstrip().endswith("}")):
                n = j - i + 1
                if n > limit:
                    out.append((n, m.group(2), i + 1))
                break
    return out


def main():
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else 80
    found = []
    for folder in ["src", "tests", "benches"]:
        for f in sorted((ROOT / folder).rglob("*.rs")):
            for n, name, line in long_functions(f, limit):
                found.append(f"{f.relative_to(ROOT)}:{line}: fn {name} is {n} lines")
    print("\n".join(found) if found else f"no function over {limit} lines")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
