"""The ``s2r`` command: preview, demos, train, eval, export, record, replay, transfer.

Exit codes: 0 success, 2 bad input (one line on stderr: the file or flag, what was wrong, what to do),
1 internal error.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")


# name -> (module with run(cfg), its config dataclass); imported on use, so `s2r replay` needs no simulator
COMMANDS = {
    "preview": ("s2r.preview", "PreviewConfig"),
    "demos": ("s2r.demos", "DemosConfig"),
    "train": ("s2r.train.loop", "TrainConfig"),
    "eval": ("s2r.evaluate", "EvalConfig"),
    "export": ("s2r.export", "ExportConfig"),
    "record": ("s2r.record", "RecordConfig"),
    "replay": ("s2r.deploy.replay", "ReplayConfig"),
    "transfer": ("s2r.transfer", "TransferConfig"),
}


def _load(name: str) -> tuple[type, Callable]:
    import importlib

    module = importlib.import_module(COMMANDS[name][0])
    return getattr(module, COMMANDS[name][1]), module.run


def main(argv: list[str] | None = None) -> int:
    import tyro

    from s2r.errors import UserError

    argv = sys.argv[1:] if argv is None else argv
    cmds = COMMANDS
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in cmds:
        names = " | ".join(cmds)
        if argv and argv[0] not in ("-h", "--help"):
            print(f"s2r: unknown command {argv[0]!r}; use one of: {names}", file=sys.stderr)
            return 2
        print(f"usage: s2r {{{names}}} [--help | flags]\n\n{__doc__}")
        return 0
    name = argv[0]
    cls, runner = _load(name)
    cfg = tyro.cli(cls, args=argv[1:], prog=f"s2r {name}")
    try:
        result = runner(cfg)
    except UserError as e:
        print(f"s2r {name}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"s2r {name}: interrupted", file=sys.stderr)
        return 130
    if isinstance(result, dict):
        import json

        print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
