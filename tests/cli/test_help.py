"""The CLI's help: every option explained, every group lists its verbs, errors show the verb's usage."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.cli.main import build_parser, main


def parsers(parser: argparse.ArgumentParser, path: str = "hilstab") -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """Every parser of the tree with its command path."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from parsers(sub, f"{path} {name}")


def test_every_option_has_help_and_every_verb_a_description() -> None:
    missing = []
    for path, parser in parsers(build_parser()):
        if not parser.description:
            missing.append(f"{path}: no description")
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
                continue
            if isinstance(action, argparse._SubParsersAction):
                listed = {a.dest: a.help for a in action._choices_actions}
                missing += [f"{path} {verb}: not listed with a help line" for verb in action.choices if not listed.get(verb)]
                continue
            if not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{path} {'/'.join(action.option_strings) or action.dest}: no help")
    assert missing == []


def test_the_walk_reaches_nested_verbs() -> None:
    paths = {p for p, _ in parsers(build_parser())}
    assert {"hilstab db upgrade", "hilstab db current", "hilstab rig root-locus", "hilstab synthesize"} <= paths


def test_a_group_lists_its_verbs_with_their_descriptions(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["db", "--help"])
    out = capsys.readouterr().out
    assert "upgrade" in out and "run the migrations" in out and "current" in out and "schema revision" in out


@pytest.mark.parametrize("argv,usage", [
    (["frf", "m.json", "--bogus"], "usage: hilstab frf"),
    (["rig", "root-locus", "--preset", "seed-rig", "--nope"], "usage: hilstab rig root-locus"),
    (["db", "current", "--x"], "usage: hilstab db current"),
    (["synthesize", "m.json", "--method", "hinf", "--contrl", "u"], "usage: hilstab synthesize"),
])
def test_a_bad_flag_prints_the_verbs_usage(capsys: pytest.CaptureFixture[str], argv: list[str], usage: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.startswith(usage) and "unrecognized arguments" in err


def test_synthesize_help_advertises_only_flags_that_work() -> None:
    (sub,) = [p for path, p in parsers(build_parser()) if path == "hilstab synthesize"]
    flags = {s for a in sub._actions for s in a.option_strings}
    assert {"--control", "--disturbance", "--performance", "--measured"} <= flags
    for word in sub.description.replace(",", " ").replace("(", " ").split():
        if word.startswith("--"):
            assert word.split("/")[0] in flags, word


def test_role_flags_act_as_the_apis_roles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a 1-dof oscillator whose channels are named f (force) and x (position), not the seed's u/w/y_t
    k, m, c = 4e4, 1.0, 4.0
    osc = {"A": [[0, 1], [-k / m, -c / m]], "B": [[0, 0], [1 / m, 1 / m]], "C": [[1, 0], [0, 1]],
           "inputs": ["f", "d"], "outputs": ["x", "v"]}
    p = tmp_path / "osc.json"
    p.write_text(json.dumps(osc))
    code = main(["synthesize", str(p), "--method", "lqr", "--control", "f", "--disturbance", "d",
                 "--performance", "x", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["verified"] is True and out["controller"]["outputs"] == ["f"]
    code = main(["synthesize", str(p), "--method", "lqr", "--disturbance", "d", "--performance", "x"])
    assert code == 2 and "control input 'u' is not in the model" in capsys.readouterr().err
    code = main(["synthesize", str(p), "--method", "lqr", "--control", "f", "--roles", '{"control": "f"}'])
    assert code == 2 and "given twice" in capsys.readouterr().err
