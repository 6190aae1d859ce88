"""Every numeric option of every subcommand is checked when parsed: one line, the option and the value, exit 2."""
import subprocess
import sys

import pytest

from ssph_core.cli.commands import build_parser, main

BAD = [
    (["mc", "advection-gaussian", "--samples", "20", "--batch", "-1"], "--batch -1: must be a positive integer"),
    (["mc", "advection-gaussian", "--samples", "20", "--batch", "0"], "--batch 0: must be a positive integer"),
    (["mc", "advection-gaussian", "--samples", "20", "--batch", "1.5"], "--batch 1.5: must be a positive integer"),
    (["mc", "advection-gaussian", "--samples", "1"], "--samples 1: must be an integer of at least 2"),
    (["mc", "advection-gaussian", "--samples", "many"], "--samples many: must be an integer of at least 2"),
    (["mc", "advection-gaussian", "--samples", "20", "--seed", "-1"], "--seed -1: must be an integer from 0"),
    (["mc", "advection-gaussian", "--samples", "20", "--seed", str(2 ** 63)],
     f"--seed {2 ** 63}: must be an integer from 0"),
    (["mc", "advection-gaussian", "--samples", "20", "--workers", "0"], "--workers 0: must be a positive integer"),
    (["mc", "advection-gaussian", "--samples", "20", "--workers", "-3"], "--workers -3: must be a positive integer"),
    (["mc", "advection-gaussian", "--samples", "20", "--out", ""], "--out '': must be a directory path"),
    (["run", "advection-gaussian", "--checkpoint-every", "nan"],
     "--checkpoint-every nan: must be a finite number of seconds greater than 0"),
    (["run", "advection-gaussian", "--checkpoint-every", "-1"], "--checkpoint-every -1: must be a finite number"),
    (["run", "advection-gaussian", "--checkpoint-every", "0"], "--checkpoint-every 0: must be a finite number"),
    (["run", "advection-gaussian", "--checkpoint-every", "inf"], "--checkpoint-every inf: must be a finite number"),
    (["run", "advection-gaussian", "--out", ""], "--out '': must be a directory path"),
    (["compare", "advection-gaussian", "--samples", "0"], "--samples 0: must be an integer of at least 2"),
    (["compare", "advection-gaussian", "--samples", "20", "--seed", "-5"], "--seed -5: must be an integer from 0"),
    (["compare", "advection-gaussian", "--samples", "20", "--reference-samples", "1"],
     "--reference-samples 1: must be an integer of at least 2"),
    (["compare", "advection-gaussian", "--samples", "20", "--workers", "0"], "--workers 0: must be a positive"),
    (["report", "advection-gaussian", "--out", "r", "--workers", "-1"], "--workers -1: must be a positive integer"),
    (["report", "advection-gaussian", "--out", ""], "--out '': must be a directory path"),
    (["plot", "RUN", "--times", "nan"], "--times nan: must be a finite time of at least 0"),
    (["plot", "RUN", "--times", "0.1", "-0.5"], "--times -0.5: must be a finite time of at least 0"),
    (["plot", "RUN", "--out", ""], "--out '': must be a directory path"),
    (["export", "RUN", "--out", ""], "--out '': must be a directory path"),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[" ".join(a[:1] + a[2:]) for a, _ in BAD])
def test_a_bad_number_is_one_line_naming_option_and_value(argv, message, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ssph: error: {message}"), captured.err
    assert captured.out == ""


def test_the_command_line_exits_2_without_a_traceback():
    proc = subprocess.run([sys.executable, "-c", "import sys; from ssph_core.cli import main; sys.exit(main())",
                           "mc", "advection-gaussian", "--samples", "20", "--batch", "-1"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr == "ssph: error: --batch -1: must be a positive integer\n" and proc.stdout == ""


def test_good_values_parse_to_numbers():
    p = build_parser()
    a = p.parse_args(["mc", "s", "--samples", "2", "--batch", "1", "--workers", "1", "--seed", str(2 ** 63 - 1)])
    assert (a.samples, a.batch, a.workers, a.seed) == (2, 1, 1, 2 ** 63 - 1)
    a = p.parse_args(["run", "s", "--checkpoint-every", "0.5"])
    assert a.checkpoint_every == 0.5
    a = p.parse_args(["compare", "s", "--samples", "10", "--reference-samples", "2"])
    assert a.reference_samples == 2 and a.seed == 0 and a.workers == 1
    assert p.parse_args(["plot", "RUN", "--times", "0", "0.25"]).times == [0.0, 0.25]


def test_other_argument_errors_still_exit_2(capsys):
    assert main(["mc", "advection-gaussian"]) == 2           # --samples missing: argparse's usage and message
    assert "--samples" in capsys.readouterr().err
    assert main(["--help"]) == 0


def test_a_closed_pipe_ends_the_output_without_a_traceback():
    """``ssph list | head -1``: the reader leaves before ssph writes; ssph exits 141 (128 + SIGPIPE), stderr empty."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from ssph_core.cli import main; sys.exit(main())",
                             "list"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                  # the reader is gone before ssph has imported its plugins
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert err == ""
