"""The wheel carries the top-level ``conf/`` tree as ``handkit/conf`` (package data), where
:data:`handkit.config.CONF_DIR` finds it when handkit is installed from a wheel; the source tree
keeps ``conf/`` at the top level. Everything else is in ``pyproject.toml``."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithConf(build_py):
    """build_py that also copies ``conf/`` (YAML files) into the built ``handkit/conf``."""

    def run(self):
        super().run()
        target = Path(self.build_lib) / "handkit" / "conf"
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(Path(__file__).resolve().parent / "conf", target,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildPyWithConf})
