"""``handkit-data convert NAME --help`` shows each converter's source, the tree it reads and its
options; a ``--src`` without that tree is refused (exit 2) naming the first missing file before any
output exists; and the tree names every file a conversion of the published-format fixture opens."""

import builtins
import io
import re
import shutil
from pathlib import Path

import pytest

from data_tools.cli import main
from data_tools.convert import CONVERTERS, create_converter, option_defaults, run_conversion
from data_tools.fixtures.freihand import make_freihand
from tests.convert.test_dexter_object import make_dexter_object
from tests.convert.test_egodexter import make_egodexter
from tests.convert.test_egohands import make_egohands
from tests.convert.test_fingerspelling5 import make_fingerspelling5
from tests.convert.test_ganerated import make_ganerated
from tests.convert.test_oxford import make_oxford
from tests.convert.test_rhd import make_rhd

#: converter -> the builder of its tiny published-format folder
FIXTURES = {
    "dexter_object": make_dexter_object, "egodexter": make_egodexter, "egohands": make_egohands,
    "fingerspelling5": make_fingerspelling5, "freihand": make_freihand, "ganerated": make_ganerated,
    "oxford": make_oxford, "rhd": make_rhd,
}


def _build(name: str, root: Path) -> Path:
    root.mkdir()
    FIXTURES[name](root)
    return root


def test_every_converter_has_a_fixture_here():
    assert sorted(FIXTURES) == sorted(CONVERTERS)


def test_convert_help_lists_every_converter_on_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["convert", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name, cls in CONVERTERS.items():
        assert re.search(rf"^  {name} +{re.escape(cls.summary)}$", out, re.MULTILINE), name


@pytest.mark.parametrize("name", sorted(CONVERTERS))
def test_converter_help_shows_source_tree_and_options(name, capsys):
    with pytest.raises(SystemExit) as e:
        main(["convert", name, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    cls = CONVERTERS[name]
    url = cls.source.split()[0]
    assert url.startswith("http") and url in out
    for line in cls.layout.strip().splitlines():
        assert f"  {line}" in out, line
    for key, default in option_defaults(name).items():
        shown = default if isinstance(default, str) else str(default).lower() if isinstance(default, bool) else str(default)
        assert re.search(rf"^  {key}={re.escape(shown)} +\S", out, re.MULTILINE), key
    if not option_defaults(name):
        assert "converter options (--option KEY=VALUE): none" in out
    for split in cls.splits:
        assert split in out


def test_egohands_help_shows_the_defaults_of_init(capsys):
    with pytest.raises(SystemExit):
        main(["convert", "egohands", "--help"])
    out = capsys.readouterr().out
    for shown in ("split_rule=official", "test_fraction=0.1", "val_fraction=0.0", "seed=0"):
        assert shown in out


def test_unknown_option_names_the_known_ones(tmp_path, capsys):
    src = _build("rhd", tmp_path / "RHD_published_v2")
    assert main(["convert", "rhd", "--src", str(src), "--out", str(tmp_path / "out"), "--option", "hand=dominant"]) == 2
    assert "converter 'rhd' has no option 'hand' (its options: hands;" in capsys.readouterr().out
    assert main(["convert", "rhd", "--src", str(src), "--out", str(tmp_path / "out"), "--option", "hands"]) == 2
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", sorted(CONVERTERS))
def test_empty_or_absent_src_is_refused_with_the_tree(name, tmp_path, capsys):
    (tmp_path / "raw").mkdir()
    out = tmp_path / "out"
    assert main(["convert", name, "--src", str(tmp_path / "raw"), "--out", str(out)]) == 2
    text = capsys.readouterr().out
    assert f"not the {name} layout: " in text and " is missing" in text
    assert CONVERTERS[name].layout.splitlines()[0] in text  # the expected tree follows the error
    assert main(["convert", name, "--src", str(tmp_path / "absent"), "--out", str(out)]) == 2
    assert "absent: source folder not found" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw"]  # neither out nor .out.partial


@pytest.mark.parametrize("name, remove, args, missing", [
    ("egohands", "metadata.mat", [], "metadata.mat"),
    ("egohands", "_LABELLED_SAMPLES", [], "_LABELLED_SAMPLES/"),
    ("oxford", "hand_dataset/validation_dataset/validation_data/images", [],
     "hand_dataset/validation_dataset/validation_data/images/"),
    ("oxford", "hand_dataset/test_dataset/test_data/annotations", ["--split", "test"],
     "hand_dataset/test_dataset/test_data/annotations/"),
    ("rhd", "evaluation/color", [], "evaluation/color/"),
    ("rhd", "training/anno_training.pickle", ["--split", "training"], "training/anno_training.pickle"),
    ("freihand", "training_scale.json", [], "training_scale.json"),
    ("freihand", "training/rgb", [], "training/rgb/"),
    ("freihand", None, ["--split", "evaluation"], "evaluation_K.json"),
    ("ganerated", "data/noObject/0001", ["--split", "val"], "a val folder: data/noObject/0001/"),
    ("dexter_object", "data/Rotate/annotations/Rotate2D.txt", [], "data/Rotate/annotations/Rotate2D.txt"),
    ("egodexter", "data/Fruits/annotation.txt_3D.txt", [], "data/Fruits/annotation.txt_3D.txt"),
    ("fingerspelling5", "dataset5/E", ["--split", "test"], "a test subject folder: dataset5/E/"),
])
def test_missing_file_is_named_before_any_output(name, remove, args, missing, tmp_path, capsys):
    src = _build(name, tmp_path / "raw")
    if remove is not None:
        path = src / remove
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    out = tmp_path / "out"
    assert main(["convert", name, "--src", str(src), "--out", str(out), *args]) == 2
    assert f"{src}: not the {name} layout: {missing}" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw"]


def _name_patterns(layout: str) -> list[re.Pattern]:
    """A regex per file name the layout shows (``<...>`` placeholders match any text, ``a.png|bmp``
    either extension)."""
    patterns = []
    for word in re.split(r"[\s/(),:;']+", layout):
        if not re.fullmatch(r"[\w<>|.+-]*\.[\w|]+", word):
            continue
        stem, ext = word.rsplit(".", 1)
        for e in ext.split("|"):
            parts = re.split(r"<[^>]+>", f"{stem}.{e}")
            patterns.append(re.compile("[^/]+".join(map(re.escape, parts))))
    return patterns


@pytest.mark.parametrize("name", sorted(CONVERTERS))
def test_tree_names_every_file_a_conversion_opens(name, tmp_path, monkeypatch):
    src = _build(name, tmp_path / "raw").resolve()
    opened = set()
    real_open = io.open

    def recording_open(file, *args, **kwargs):
        if isinstance(file, (str, Path)) and Path(file).resolve().is_relative_to(src):
            opened.add(Path(file).resolve().relative_to(src).as_posix())
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", recording_open)
    monkeypatch.setattr(io, "open", recording_open)
    run_conversion(create_converter(name), src, tmp_path / "out", progress=False)
    patterns = _name_patterns(CONVERTERS[name].layout)
    assert opened
    unnamed = sorted(f for f in opened if not any(p.fullmatch(Path(f).name) for p in patterns))
    assert unnamed == [], f"{name}: files read but not shown in its layout"
