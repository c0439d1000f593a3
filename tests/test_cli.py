"""The command line, end to end on the toy task: list, demos, fit, run, report, and its errors."""

from __future__ import annotations

import pandas as pd
import pytest

from irlbench.cli import main
from tests.protocols.test_protocol import TOY, write


def test_list(capsys):
    assert main(["list", "methods"]) == 0
    out = capsys.readouterr().out
    assert "graphirl" in out and "consumes=boxes" in out
    assert main(["list", "protocols"]) == 0
    assert "quickstart" in capsys.readouterr().out


def test_demos_prints_key_and_success_rate(tmp_path, capsys):
    assert main(["demos", "toy/reach", "--n", "4", "--seed", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "key " in out and "success rate 1.000" in out
    key = out.split()[1]
    assert main(["demos", "toy/reach", "--n", "4", "--seed", "1", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.split()[1] == key


def test_speed_prints_the_ratio_and_writes_a_calibration_reports_can_read(tmp_path, capsys):
    from irlbench.protocols.speed import read_calibration

    out = tmp_path / "baselines"  # made by the writer
    assert main(["speed", "--rounds", "1", "--sac-steps", "5", "--write", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "[round 1/1]" in captured.err and "environment notes' machine" in captured.out
    path = out / "speed_calibration.json"
    assert f"written to {path}" in captured.out and sorted(p.name for p in out.iterdir()) == [path.name]
    cal = read_calibration(path)
    assert cal["notes_reference_speed"] == pytest.approx(90.0 * cal["ratio"]) and len(cal["rounds"]) == 1


def test_speed_calibration_is_read_from_the_path_its_caller_names(tmp_path):
    import re

    from irlbench.cli import committed_speed_calibration
    from irlbench.protocols.speed import read_calibration, write_calibration
    from irlbench.tasks.errors import IrlbenchError

    assert read_calibration() is None  # protocols know no file of their own
    assert read_calibration(tmp_path / "none.json") is None
    cal = read_calibration(committed_speed_calibration())  # the committed file, found by the CLI
    assert cal is not None and cal["notes_reference_speed"] > 0 and len(cal["rounds"]) >= 3
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(IrlbenchError, match=f"{re.escape(str(blocker))}.*pass --out a writable folder"):
        write_calibration(cal, blocker)


def test_importing_the_speed_module_imports_no_torch():
    import subprocess
    import sys

    # reports import read_calibration and REFERENCE_WORK from it, and must not pay for torch
    code = "import sys, irlbench.protocols.speed; print('torch' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_agreement_command_parses_and_names_its_output_folder(tmp_path, capsys):
    from pathlib import Path

    from irlbench.cli import build_parser

    with pytest.raises(SystemExit) as exit_:
        main(["agreement", "xmagical", "--help"])
    assert exit_.value.code == 0
    assert "--out" in capsys.readouterr().out
    args = build_parser().parse_args(["agreement", "xmagical", "--out", str(tmp_path), "--quick"])
    assert args.out == tmp_path and args.quick and args.venv is None
    assert build_parser().parse_args(["agreement", "xmagical"]).out == Path("reports/agreement")


def test_agreement_report_goes_where_its_caller_says_and_an_unwritable_folder_is_named(tmp_path):
    from irlbench.tools.xmagical_agreement import main as agreement_main
    from irlbench.tools.xmagical_agreement import write_report

    path = write_report(["# title", "body"], tmp_path / "a" / "b")
    assert path == tmp_path / "a" / "b" / "xmagical.md" and path.read_text() == "# title\nbody\n"
    blocker = tmp_path / "file"
    blocker.write_text("")
    # refused before the reference venv is built, with the path and the fix
    assert main(["agreement", "xmagical", "--out", str(blocker / "sub"), "--venv", str(tmp_path / "venv")]) == 2
    assert agreement_main(["--out", str(blocker), "--venv", str(tmp_path / "venv")]) == 2
    assert not (tmp_path / "venv").exists()
    with pytest.raises(SystemExit):
        agreement_main([])  # the module has no default folder: --out is required


def test_agreement_probe_reads_our_controller_by_its_module_path():
    from pathlib import Path

    from irlbench.tasks.xmagical import controller
    from irlbench.tools.xmagical_agreement import PROBE, controller_path

    assert PROBE.is_file() and controller_path() == Path(controller.__file__).resolve()


def test_demo_progress_writes_a_few_lines_to_a_log_and_one_line_to_a_terminal():
    import io

    from irlbench.cli import demo_progress

    log = io.StringIO()
    report = demo_progress(log)
    for i in range(1, 1001):
        report(i, 1000)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in log.getvalue()
    assert lines[0].startswith("  100/1000 demos; elapsed") and lines[-1].startswith("  1000/1000 demos")
    assert all("ETA" in line for line in lines)

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    report = demo_progress(term)
    for i in range(1, 6):
        report(i, 5)
    assert term.getvalue().count("\r") == 5 and term.getvalue().endswith("ETA 0m00s\n")


@pytest.mark.parametrize("argv, message", [
    (["fit", "xirll", "toy/reach"], "unknown method 'xirll'; known: env_reward, graphirl"),
    (["demos", "toy/rech"], "unknown task 'toy/rech'"),
    (["demos", "toy/reach", "--demonstrator", "human"], "unknown demonstrator of toy/reach 'human'; known: scripted"),
    (["run", "quikstart"], "did you mean 'quickstart'"),
])
def test_bad_input_is_a_clear_error_and_nonzero_exit(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_run_then_report(tmp_path, capsys):
    proto = write(tmp_path, TOY)
    out = tmp_path / "results"
    assert main(["run", str(proto), "--profile", "smoke", "--serial", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "[run 4/4]" in captured.err and "ETA" in captured.err
    assert "4 measurements made" in captured.out  # zero action per seed, the offline check, the reward curves
    assert main(["report", str(proto), "--profile", "smoke", "--out", str(out)]) == 0
    folder = out / "toy" / "smoke"
    for name in ("report.md", "success_vs_steps.png", "success_vs_steps.pdf", "reward_curves.png",
                 "reward_curves.pdf", "results.parquet"):
        assert (folder / name).stat().st_size > 0, name
    df = pd.read_parquet(folder / "results.parquet")
    assert set(df.method) == {"env_reward", "graphirl"} and df.seed.nunique() == 2
    report = (folder / "report.md").read_text()
    assert "profile `smoke`" in report and "| graphirl | 6 | 2 | 300 |" in report
    assert "Kendall" in report and "Deviations" in report


def test_a_run_skips_measurements_whose_model_is_gone_and_says_how_to_get_them(tmp_path, capsys):
    import shutil

    proto = write(tmp_path, TOY.replace("seeds = 2", "seeds = 1"))
    out = tmp_path / "results"
    assert main(["run", str(proto), "--serial", "--out", str(out)]) == 0
    shutil.rmtree(out / "cache" / "models")
    for path in (out / "toy" / "smoke" / "measurements" / "offline").glob("*.json"):
        path.unlink()
    capsys.readouterr()
    assert main(["run", str(proto), "--serial", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "0 measurements made" in captured.out and "worker(s)" not in captured.err  # nothing started
    assert "1 measurement skipped: 1 reward model is not in the cache" in captured.err
    assert f"irlbench run {proto} --profile smoke --out {out} --refit-missing" in captured.err
    assert main(["run", str(proto), "--serial", "--out", str(out), "--refit-missing"]) == 0
    captured = capsys.readouterr()
    assert "[fit 1/1]" in captured.err and "1 measurements made" in captured.out
    assert main(["report", str(proto), "--out", str(out)]) == 0
