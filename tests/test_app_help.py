"""Each Hydra app's ``--help`` (conf/hydra/help/<app>.yaml) shows its own usage and config groups, as
the user types them (teleop's ``scenario=``, not ``teleop/scenario``), with every option of each group,
and no group of another app."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from handkit.config import CONF_DIR
from tests.app_runner import run_app


def _main(app: str):
    import importlib

    return importlib.import_module(f"handkit.cli.{app}").main


def _groups(app: str) -> dict[str, list[str]]:
    """The app's own config groups (its defaults tree, as typed on the command line) -> their options."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name=app, return_hydra_config=True)
    GlobalHydra.instance().clear()
    groups = [g for g in cfg.hydra.runtime.choices if not g.startswith("hydra") and "@" not in g]
    dirs = [Path(CONF_DIR) / "teleop"] * (app == "teleop") + [Path(CONF_DIR)]  # teleop.yaml's search path
    return {g: sorted(p.stem for p in next(d / g for d in dirs if (d / g).is_dir()).glob("*.yaml")) for g in groups}


@pytest.mark.parametrize("app", ["train", "eval", "teleop", "capture"])
def test_help_lists_the_apps_own_groups_with_every_option(app, capsys):
    assert run_app(_main(app), [f"handkit-{app}", "--help"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"handkit-{app}: ") and f"Usage: handkit-{app}" in text
    listing = text.split("== Config groups (group=option) ==")[1].split("== Settings")[0]
    entries = {}
    for line in listing.splitlines():
        if line and not line.startswith(" "):
            group, _, options = line.partition(":")
            entries[group] = options
        elif line.strip() and entries:
            entries[group] += " " + line
    groups = _groups(app)
    assert set(entries) == set(groups), f"conf/hydra/help/{app}.yaml lists {sorted(entries)}, the app has {sorted(groups)}"
    for group, options in groups.items():
        missing = [o for o in options if o not in entries[group].replace(",", " ").split()]
        assert not missing, f"conf/hydra/help/{app}.yaml: {group}= lacks {missing}"
    assert "== Config ==" in text  # the composed config follows
    if app == "teleop":  # its groups live in conf/teleop/ and are typed without that prefix
        assert "teleop/scenario" not in listing and "teleop/pilot" not in listing



HEAVY = ("torch", "lightning", "mujoco", "mediapipe", "pandas", "matplotlib", "timm", "onnxruntime")


def test_the_command_line_modules_import_no_heavy_library_before_a_run_starts():
    """``--help`` and argument errors answer in about a second: importing a CLI module (what the console
    script does before parsing) pulls in none of the libraries a run needs (torch alone takes 2-3 s)."""
    import subprocess
    import sys

    code = ("import sys, importlib\n"
            "for m in ['train', 'eval', 'capture', 'teleop', 'export', 'report']:\n"
            "    importlib.import_module('handkit.cli.' + m)\n"
            f"print(sorted(h for h in {HEAVY!r} if h in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("app", ["train", "teleop"])
def test_help_composes_the_overrides_given_with_it(app, capsys):
    override = {"train": "experiment=det_centernet", "teleop": "pilot=closed_loop"}[app]
    assert run_app(_main(app), [f"handkit-{app}", override, "--help"]) == 0
    config = capsys.readouterr().out.split("== Config ==")[1]
    assert {"train": "name: centernet", "teleop": "name: closed_loop"}[app] in config


def test_a_required_setting_left_open_in_the_yaml_is_still_a_setting():
    """``pilot.source: ???`` (missing until given) is a setting: giving it is not a typo."""
    from handkit.cli.app import unknown_setting

    assert unknown_setting("teleop", ["pilot=capture", "pilot.source=clip.mp4"]) is None
    assert "did you mean pilot.source" in unknown_setting("teleop", ["pilot=capture", "pilot.sorce=clip.mp4"])
    assert unknown_setting("train", ["-m", "trainer.max_step=1,2"]) is None  # a sweep: Hydra's to report
