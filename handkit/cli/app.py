"""The Hydra apps' entry point: ``@hydra_app("train")`` wraps a task function in ``hydra.main`` and
answers ``--help`` / ``-h`` itself, from the app's help template (``conf/hydra/help/<app>.yaml``)
and the composed config, without Hydra's listing of every config group (about 3 s on 2 cores: the
templates do not print it). The CLI modules import torch and Lightning inside the functions that
use them, so ``--help`` and argument errors come back in about a second."""

from __future__ import annotations

import functools
import os
import string
import sys
from collections.abc import Callable
from typing import Any

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf, open_dict

from handkit.config import CONF_DIR, register_resolvers

HELP_FLAGS = ("--help", "-h")


def launched_rank() -> int:
    """This process's rank as its launcher set it before Lightning starts: ``RANK`` (torchrun),
    ``SLURM_PROCID`` (srun), or the ``NODE_RANK`` / ``LOCAL_RANK`` Lightning gives the processes it
    starts for ``strategy=ddp``. 0 for the process the user started (the one that owns the run
    folder); non-zero for any other process of a distributed run."""
    ranks = [int(os.environ.get(k) or 0) for k in ("RANK", "SLURM_PROCID", "NODE_RANK", "LOCAL_RANK")]
    return max(ranks)


def app_help(config_name: str, args: list[str]) -> str:
    """``conf/hydra/help/<app>``'s template filled with the config composed from the ``key=value``
    overrides in ``args`` (unresolved, without its ``hydra`` part), as Hydra's ``--help`` prints it."""
    register_resolvers()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=[a for a in args if not a.startswith("-")],
                          return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()
    template = str(cfg.hydra.help.template)
    with open_dict(cfg):
        del cfg["hydra"]
    return string.Template(template).safe_substitute(CONFIG=OmegaConf.to_yaml(cfg))


def hydra_app(config_name: str) -> Callable[[Callable[[Any], Any]], Callable[[], Any]]:
    """``hydra.main`` for ``conf/<config_name>.yaml``, with :func:`app_help` answering ``--help``."""

    def wrap(task: Callable[[Any], Any]) -> Callable[[], Any]:
        hydra_main = hydra.main(version_base="1.3", config_path=CONF_DIR, config_name=config_name)(task)

        @functools.wraps(task)
        def main() -> Any:
            if any(a in HELP_FLAGS for a in sys.argv[1:]):
                print(app_help(config_name, sys.argv[1:]))
                return None
            return hydra_main()

        return main

    return wrap
