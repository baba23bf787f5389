"""The Hydra apps' entry point: ``@hydra_app("train")`` wraps a task function in ``hydra.main``.

- ``--help`` / ``-h`` is answered here, from the app's help template (``conf/hydra/help/<app>.yaml``)
  and the composed config, without Hydra's listing of every config group (about 3 s on 2 cores:
  the templates do not print it).
- A ``key=value`` override that names no setting is refused before anything runs, with the nearest
  setting names (:func:`unknown_setting`), instead of Hydra's "use +key=" advice.
- A :class:`UsageError` (what the pre-flight checks raise: a missing dataset or checkpoint, a logger
  whose package is not installed) prints one ``error:`` line and exits with code 2.

The CLI modules import torch and Lightning inside the functions that use them, so all of this
answers in about a second."""

from __future__ import annotations

import difflib
import functools
import importlib.util
import os
import string
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf, open_dict

from handkit.config import CONF_DIR, register_resolvers

HELP_FLAGS = ("--help", "-h")
#: Logger classes (``_target_`` prefix) -> the package each needs and the extra that installs it.
LOGGER_PACKAGES = {"lightning.pytorch.loggers.WandbLogger": ("wandb", "wandb"),
                   "lightning.pytorch.loggers.MLFlowLogger": ("mlflow", "mlflow"),
                   "aim.": ("aim", "aim")}


class UsageError(ValueError):
    """A run that cannot start as configured; the message names the setting and what to do."""


def launched_rank() -> int:
    """This process's rank as its launcher set it before Lightning starts: ``RANK`` (torchrun),
    ``SLURM_PROCID`` (srun), or the ``NODE_RANK`` / ``LOCAL_RANK`` Lightning gives the processes it
    starts for ``strategy=ddp``. 0 for the process the user started (the one that owns the run
    folder); non-zero for any other process of a distributed run."""
    ranks = [int(os.environ.get(k) or 0) for k in ("RANK", "SLURM_PROCID", "NODE_RANK", "LOCAL_RANK")]
    return max(ranks)


def _compose(config_name: str, overrides: list[str]) -> DictConfig:
    """``conf/<config_name>.yaml`` with ``overrides``, its ``hydra`` part included (outside a Hydra app)."""
    register_resolvers()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            return compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()


def app_help(config_name: str, args: list[str]) -> str:
    """``conf/hydra/help/<app>``'s template filled with the config composed from the ``key=value``
    overrides in ``args`` (unresolved, without its ``hydra`` part), as Hydra's ``--help`` prints it."""
    cfg = _compose(config_name, [a for a in args if not a.startswith("-")])
    template = str(cfg.hydra.help.template)
    with open_dict(cfg):
        del cfg["hydra"]
    return string.Template(template).safe_substitute(CONFIG=OmegaConf.to_yaml(cfg))


def unknown_setting(config_name: str, args: list[str]) -> str | None:
    """The message for the first ``key=value`` in ``args`` whose key is not a setting of the config
    composed from its group choices, with up to three close names; None when every key exists (or
    when the question cannot be asked here: a sweep, a ``+key`` / ``~key``, ``hydra.*``, or group
    choices that do not compose, which Hydra reports itself)."""
    if any(a in ("-m", "--multirun") for a in args):
        return None
    plain = [a for a in args if not a.startswith("-") and "=" in a]
    dotted = [a.split("=", 1)[0] for a in plain if "." in a.split("=", 1)[0]]
    dotted = [k for k in dotted if not k.startswith(("+", "~", "hydra."))]
    if not dotted:
        return None
    try:
        base = _compose(config_name, [a for a in plain if a.split("=", 1)[0] not in dotted])
    except Exception:  # noqa: BLE001 (a wrong group choice: Hydra's own message lists the options)
        return None
    for key in dotted:
        node, walked = base, []
        for part in key.split("."):
            if not isinstance(node, DictConfig) or part not in list(node.keys()):  # keys(): also ??? (missing) ones
                where = ".".join(walked)
                names = list(node.keys()) if isinstance(node, DictConfig) else []
                close = difflib.get_close_matches(part, [str(n) for n in names], n=3, cutoff=0.6)
                hint = (f"; did you mean {' or '.join(('.'.join([*walked, c])) for c in close)}?" if close else
                        f"; its settings: {', '.join(map(str, names))}" if names else "")
                return f"{key}=...: {where or 'the config'} has no setting {part!r}{hint} (+{key}=... adds a new key)"
            node = node._get_node(part)  # the node itself: no interpolation is resolved
            walked.append(part)
    return None


def hydra_app(config_name: str) -> Callable[[Callable[[Any], Any]], Callable[[], Any]]:
    """``hydra.main`` for ``conf/<config_name>.yaml``, with :func:`app_help` answering ``--help``."""

    def wrap(task: Callable[[Any], Any]) -> Callable[[], Any]:
        @functools.wraps(task)
        def guarded(cfg: DictConfig) -> Any:
            try:
                return task(cfg)
            except UsageError as e:
                print(f"error: {e}", file=sys.stderr)
                sys.exit(2)

        hydra_main = hydra.main(version_base="1.3", config_path=CONF_DIR, config_name=config_name)(guarded)

        @functools.wraps(task)
        def main() -> Any:
            if any(a in HELP_FLAGS for a in sys.argv[1:]):
                print(app_help(config_name, sys.argv[1:]))
                return None
            problem = unknown_setting(config_name, sys.argv[1:])
            if problem:
                print(f"error: {problem}", file=sys.stderr)
                sys.exit(2)
            return hydra_main()

        return main

    return wrap


def preflight_train(cfg: DictConfig) -> None:
    """What ``handkit-train`` checks before it builds anything: the dataset (``data.root`` holds one, or
    ``data.synth`` will generate it), the checkpoints named by ``ckpt_path`` / ``init_from`` (one of
    the two), and the packages of the chosen loggers. UsageError naming the setting."""
    from handkit.data.roots import check_dataset_root

    if cfg.get("init_from") and cfg.get("ckpt_path"):
        raise UsageError(f"init_from={cfg.init_from} and ckpt_path={cfg.ckpt_path}: give one (ckpt_path resumes "
                         "the whole run; init_from starts a new run from a checkpoint's network weights)")
    try:
        check_dataset_root(cfg.data.root, cfg.data.get("synth"))
    except (FileNotFoundError, FileExistsError) as e:
        raise UsageError(str(e)) from e
    for key in ("ckpt_path", "init_from"):
        if cfg.get(key) and not Path(str(cfg[key])).is_file():
            raise UsageError(f"{key}={cfg[key]}: no such checkpoint file")
    for name, logger in (cfg.get("logger") or {}).items():
        target = str((logger or {}).get("_target_", ""))
        for prefix, (package, extra) in LOGGER_PACKAGES.items():
            if target.startswith(prefix) and importlib.util.find_spec(package) is None:
                raise UsageError(f"logger={name} needs the {package} package, which is not installed: "
                                 f'pip install -e ".[{extra}]" (or another logger: logger=csv_tensorboard)')
