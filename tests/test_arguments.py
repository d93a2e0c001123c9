"""The command-line conventions every warpgran command shares: one list syntax, every default
in the help, and a mistake as one line with exit code 2."""

import pytest

from warpgran.ensemble import arguments


def test_one_list_syntax():
    ap = arguments.parser("t", "t")
    arguments.add_list(ap, "--batches", int, (1,), "batches")
    assert ap.parse_args(["--batches", "1", "16", "128"]).batches == [1, 16, 128]
    assert ap.parse_args(["--batches", "1,16,128"]).batches == [1, 16, 128]  # the older form, still read
    assert ap.parse_args([]).batches == [1]
    with pytest.raises(SystemExit):
        ap.parse_args(["--batches", "x"])


def test_a_mistake_is_one_line_and_exit_code_2(capsys):
    ap = arguments.parser("tool", "t")
    arguments.add_list(ap, "--phi", float, (0.6, 0.75), "packing fractions")
    assert "(default: 0.6 0.75)" in " ".join(ap.format_help().split())  # a list's default as it is typed
    for argv, needle in ((["--phi", "dense"], "--phi: 'dense' is not a valid float"),
                         (["--phi", ","], "--phi: expected at least one value"),
                         (["--density", "1"], "unrecognized arguments: --density 1")):
        with pytest.raises(SystemExit) as e:
            ap.parse_args(argv)
        assert e.value.code == arguments.EXIT_USAGE == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("tool: error: ") and needle in err, err
        assert err.endswith(" (see --help)\n")
