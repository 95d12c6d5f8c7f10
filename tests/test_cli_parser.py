"""The command line's parser built for one sub-command parses, helps and fails as the whole parser does."""

import contextlib
import io

import pytest

from flexbeam import cli

#: Command lines per sub-command: valid ones, help, and wrong ones (the errors' text compared).
ARGVS = {
    "model": [["c.toml"], ["c.toml", "--modes", "4", "--json", "--plot", "x.png"],
              ["c.toml", "--modes", "0"], ["--help"]],
    "design": [["c.toml", "--combinations", "--limits", "--limit-horizon", "50"],
               ["c.toml", "--youla-settling", "0.04", "5e-5"], ["c.toml", "--bogus"], ["--help"]],
    "plan": [["c.toml", "--target", "0.4", "--from", "0,0,0,0,0,0,0,0"], ["c.toml"], ["-h"]],
    "explicit": [["build", "c.toml", "--out", "l.npz", "--complete", "--workers", "2"],
                 ["check", "l.npz", "--samples", "5"], ["info", "l.npz", "--json"], [],
                 ["build", "--help"], ["check", "--help"], ["info", "--help"], ["--help"]],
    "simulate": [["c.toml", "--controller", "c1", "--duration", "30"],
                 ["c.toml", "--controller", "zv", "--out", "d", "--mat", "--seed", "3",
                  "--target", "step:0.2", "--disturbance", "sine:1@5"],
                 ["c.toml", "--case-of", "d", "7"], ["c.toml", "--law-fallback", "x"],
                 ["c.toml", "--duration", "abc"], ["c.toml", "--bogus"], ["--help"]],
    "compare": [["c.toml", "--out", "d"], ["c.toml", "--out", "d", "--json", "--law", "l.npz"],
                ["c.toml"], ["--help"]],
    "campaign": [["c.toml", "--cases", "10", "--workers", "2", "--controllers", "c1,zv"],
                 ["c.toml", "--cases", "-1"], ["--help"]],
    "export": [["c.toml", "--out", "d", "--float", "float"], ["c.toml", "--float", "half"],
               ["--help"]],
    "fmu": [["controller", "c.toml", "--out", "x.fmu", "--fmi-version", "3"],
            ["plant", "c.toml", "--out", "x.fmu"], ["plant", "--help"], ["--help"], []],
    "excite": [["c.toml", "--signal", "chirp", "--out", "e.csv"], ["c.toml", "--out", "e.csv"],
               ["--help"]],
    "identify": [["log.csv", "--config", "c.toml", "--modes", "2"], ["--help"]],
}


def _parse(parser, argv):
    """(namespace or None, exit code or None, stdout, stderr) of ``parser.parse_args``."""
    out, err = io.StringIO(), io.StringIO()
    ns, code = None, None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            ns = vars(parser.parse_args(argv))
        except SystemExit as exc:
            code = exc.code
    return ns, code, out.getvalue(), err.getvalue()


def test_every_command_has_command_lines():
    assert set(ARGVS) == set(cli.COMMANDS)


@pytest.mark.parametrize("command", cli.COMMANDS)
def test_the_parser_of_one_command_is_the_whole_parser_for_it(command, monkeypatch):
    """The namespace (values, defaults, the function run), the exit code and the text printed
    (help, usage, error) are the same from build_parser(command) as from build_parser(), for
    right and wrong command lines, and the one-command parser holds only that command (and
    identify's with excite's)."""
    monkeypatch.setenv("COLUMNS", "100")
    whole = cli.build_parser()
    one = cli.build_parser(command)
    for argv in ARGVS[command]:
        want = _parse(whole, [command, *argv])
        got = _parse(one, [command, *argv])
        assert got == want, argv
    assert any(r[1] == 0 and r[2] for r in (_parse(one, [command, "--help"]),))
    sub = next(a for a in one._actions if a.dest == "command")
    extra = {"excite": {"identify"}, "identify": {"excite"}}.get(command, set())
    assert set(sub.choices) == {command} | extra


def test_the_top_level_usage_and_errors_are_unchanged(monkeypatch):
    """An unrecognised argument is reported by the top level, whose usage line lists every
    sub-command either way; no, an unknown or an empty sub-command builds the whole parser."""
    monkeypatch.setenv("COLUMNS", "100")
    whole = _parse(cli.build_parser(), ["simulate", "c.toml", "--bogus"])
    one = _parse(cli.build_parser("simulate"), ["simulate", "c.toml", "--bogus"])
    assert one == whole and whole[1] == 2 and "{model,design,plan," in whole[3]
    for argv in ([], ["bogus"], ["--help"], ["-h", "simulate"]):
        assert _parse(cli.build_parser(), argv)[1] in (0, 2)
    with pytest.raises(ValueError, match="command = 'bogus'"):
        cli.build_parser("bogus")


def test_main_builds_the_one_command_parser(monkeypatch):
    """main() parses with build_parser(argv[0]) when argv[0] is a sub-command, else with the
    whole parser (the help and errors of `flexbeam`, `flexbeam bogus`)."""
    seen = []
    real = cli.build_parser

    def spy(command=None):
        seen.append(command)
        return real(command)

    monkeypatch.setattr(cli, "build_parser", spy)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        for argv in (["simulate", "--help"], ["bogus"], []):
            with pytest.raises(SystemExit):
                cli.main(argv)
    assert seen == ["simulate", None, None]
