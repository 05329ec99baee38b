"""House rules that hold by construction: no function under s2r/, tasks/ or randomizers/ longer than 80 lines."""

import ast

from conftest import ROOT

LIMIT = 80


def long_functions(limit: int = LIMIT) -> list[str]:
    out = []
    for folder in ("s2r", "tasks", "randomizers"):
        for path in sorted((ROOT / folder).glob("**/*.py")):
            if folder == "s2r" and path.relative_to(ROOT / "s2r").parts[0] in ("tasks", "randomizers"):
                continue  # the links to tasks/ and randomizers/, counted once
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > limit:
                        out.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_no_function_longer_than_80_lines():
    assert long_functions() == []


if __name__ == "__main__":
    print("\n".join(long_functions()) or f"no function over {LIMIT} lines")
