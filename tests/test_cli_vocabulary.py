"""One vocabulary on the command line: defaults shown once, old option names named, splits and
--force the same on every command."""

import argparse

import pytest

from toolchain.cli import build_parser, main


def _subcommands(parser, name="snn-deploy"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, child in action.choices.items():
                yield from _subcommands(child, f"{name} {sub}")
            return
    yield name, parser


COMMANDS = list(_subcommands(build_parser()))


@pytest.mark.parametrize("name, parser", COMMANDS, ids=[n for n, _ in COMMANDS])
def test_every_option_has_help_and_shows_its_default_once(name, parser):
    for action in parser._actions:
        if not action.option_strings or action.help == argparse.SUPPRESS or action.dest == "help":
            continue
        assert action.help, f"{name} {action.option_strings[0]} has no help"
        if action.default not in (None, False, argparse.SUPPRESS) and not action.required:
            shown = " ".join(parser._get_formatter()._expand_help(action).split())
            assert "default" in shown, f"{name} {action.option_strings[0]}"
            assert shown.count("(default") <= 1


@pytest.mark.parametrize("name, parser", COMMANDS, ids=[n for n, _ in COMMANDS])
def test_out_is_a_folder_and_every_writer_has_force(name, parser):
    flags = {flag for action in parser._actions for flag in action.option_strings
             if action.help != argparse.SUPPRESS}
    if flags & {"--out", "--json", "--h5", "--png"}:
        assert "--force" in flags, name
    out = next((a for a in parser._actions if "--out" in a.option_strings and a.help != argparse.SUPPRESS), None)
    if out is not None:
        assert out.metavar == "DIR" or "folder" in out.help or "directory" in out.help, name


@pytest.mark.parametrize("argv, new", [
    (["simulate", "exp", "--data", "d.h5", "--out", "r.json"], "--json"),
    (["simulate", "exp", "--data", "d.h5", "--samples", "4"], "--limit"),
    (["baseline", "c.pt", "--json", "b.json", "--split", "test_in"], "--splits"),
    (["data", "generate", "--out", "d.h5", "--samples", "3"], "--h5"),
    (["targets", "--json"], "--format json"),
])
def test_an_old_option_name_says_its_new_one(argv, new, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and f"is now {new}" in capsys.readouterr().err


def test_unknown_split_is_one_line(tmp_path, capsys):
    from toolchain.commands.options import parse_splits
    from toolchain.errors import ToolchainError

    assert parse_splits("test") == ["test"] and parse_splits("test_in, test_out") == ["test_in", "test_out"]
    with pytest.raises(ToolchainError, match="unknown split in_domain; choose from train, test_in, test_out, test"):
        parse_splits("in_domain")


def test_train_refuses_to_overwrite_an_earlier_training_without_force(tmp_path, capsys):
    (tmp_path / "metrics.json").write_text("{}")
    assert main(["train", "--model", "cnn-dvs", "--data", "missing.h5", "--out", str(tmp_path)]) == 1
    assert "already holds metrics.json; pass --force" in capsys.readouterr().err
