"""The ``s2r`` command: preview, demos, train, eval, export, record, replay.

Exit codes: 0 success, 2 bad input (one line on stderr: the file or flag, what was wrong, what to do),
1 internal error.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")


def _commands() -> dict[str, tuple[type, Callable]]:
    """name -> (config dataclass, runner); imported lazily so `s2r replay` needs no simulator."""
    from s2r.demos import DemosConfig
    from s2r.preview import PreviewConfig

    def lazy(module: str) -> Callable:
        def call(cfg):
            import importlib

            return importlib.import_module(module).run(cfg)

        return call

    cmds: dict[str, tuple[type, Callable]] = {
        "preview": (PreviewConfig, lazy("s2r.preview")),
        "demos": (DemosConfig, lazy("s2r.demos")),
    }
    try:
        from s2r.train.config import EvalConfig, TrainConfig

        cmds["train"] = (TrainConfig, lazy("s2r.train.ppo"))
        cmds["eval"] = (EvalConfig, lazy("s2r.train.evaluate"))
    except ImportError:
        pass
    try:
        from s2r.export import ExportConfig

        cmds["export"] = (ExportConfig, lazy("s2r.export"))
    except ImportError:
        pass
    try:
        from s2r.deploy.record import RecordConfig
        from s2r.deploy.replay import ReplayConfig

        cmds["record"] = (RecordConfig, lazy("s2r.deploy.record"))
        cmds["replay"] = (ReplayConfig, lazy("s2r.deploy.replay"))
    except ImportError:
        pass
    return cmds


def main(argv: list[str] | None = None) -> int:
    import tyro

    from s2r.errors import UserError

    argv = sys.argv[1:] if argv is None else argv
    cmds = _commands()
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in cmds:
        names = " | ".join(cmds)
        if argv and argv[0] not in ("-h", "--help"):
            print(f"s2r: unknown command {argv[0]!r}; use one of: {names}", file=sys.stderr)
            return 2
        print(f"usage: s2r {{{names}}} [--help | flags]\n\n{__doc__}")
        return 0
    name = argv[0]
    cls, runner = cmds[name]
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
