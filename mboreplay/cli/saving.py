"""`--save`: where `replay`, `events` and `check` write each log's result file.

One log: `--save FILE.npz`, or an existing directory. Several logs: an existing directory, one
`NAME.KIND.npz` per log (NAME: the log's file or directory name). Checked before any work.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mboreplay.errors import ConfigError

if TYPE_CHECKING:
    from pathlib import Path

    from mboreplay.log import JointLog
    from mboreplay.results import SavedResult

SAVE_HELP = ("Save the result (mboreplay.results): FILE.npz for one log, or a directory "
             "(one NAME.{kind}.npz per log).")


def save_targets(save: Path | None, logs: list[Path], kind: str) -> dict[Path, Path]:
    """Log → the result file `--save` names for it; {} without --save. ConfigError if unusable."""
    from mboreplay.atomic import check_output_dir

    if save is None:
        return {}
    if save.is_dir():
        targets = {log: save / f"{log.name}.{kind}.npz" for log in logs}
        names = [t.name for t in targets.values()]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ConfigError(f"--save {save}: several logs would write {', '.join(twice)}; "
                              "save them in separate runs")
        return targets
    if len(logs) != 1:
        raise ConfigError(f"--save {save}: {len(logs)} logs need an existing directory (one "
                          f"NAME.{kind}.npz per log)")
    if save.suffix != ".npz":
        raise ConfigError(f"--save {save}: a result file is an .npz file (or give a directory)")
    check_output_dir(save, "--save")
    return {logs[0]: save}


def save_result(result: SavedResult, target: Path | None, log: JointLog, command: str,
                config: dict[str, Any], options: dict[str, Any]) -> None:
    """Record the provenance on `result` and save it to `target` (nothing when None)."""
    from mboreplay.results import provenance_of

    if target is None:
        return
    result.provenance = provenance_of(log, command, config, options)
    result.save(target)
