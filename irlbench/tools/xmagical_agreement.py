"""Agreement of our SweepToTop with the original x-magical 0.0.4, written as ``xmagical.md`` into ``--out``.

Run ``irlbench agreement xmagical --out DIR`` (or ``python -m irlbench.tools.xmagical_agreement --out DIR``;
about two minutes on 2 cores); the committed report is ``reports/agreement/xmagical.md``, made from the repository
root with ``irlbench agreement xmagical``. It creates the reference venv if it is missing (``--venv``, else
``$IRLBENCH_XMAGICAL_REF_VENV``, else ``.xmagical-ref-venv`` in the current directory; git-ignored at the
repository root), with ``pip install x-magical==0.0.4`` (pymunk 5.6, gym 0.26), runs
``xmagical_reference_probe.py`` there on the same layouts and action sequences as ours, and compares:

1. reset-state distributions (robot pose, common block y, slot use) and the state function on equal layouts;
2. the robot's pose after identical open-loop action sequences, without and with contacts, and (2b) step by step
   under contact: many seeded sequences per embodiment that turn and drive the end effector into blocks and walls,
   with a tolerance on the worst step of the first 16 after contact begins;
3. the final score of the same scripted policy (``controller.Sweeper``) on the same layouts;
4. the rendered layout at 384 x 384 (pixel agreement, per-object overlap and centroids);
5. speed: env steps/s of the original's State and Pixels envs and ours, in the same run.

Each check has a tolerance stated (and justified) in the report; the exit status is 1 if one fails.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from irlbench.tasks.errors import ConfigError

VENV_ENV = "IRLBENCH_XMAGICAL_REF_VENV"
DEFAULT_VENV = Path(".xmagical-ref-venv")  # relative to the current directory, as the command is run
PROBE = Path(__file__).with_name("xmagical_reference_probe.py")  # a script for the reference venv's python
REPORT_NAME = "xmagical.md"
COMMAND = "irlbench agreement xmagical"
EMBS = ("gripper", "shortstick", "mediumstick", "longstick")
CREATE_HINT = (f"python -m venv {DEFAULT_VENV} && {DEFAULT_VENV}/bin/pip install x-magical==0.0.4 "
               f"(or run `{COMMAND}`, which does it; --venv or {VENV_ENV} overrides the path)")


def controller_path() -> Path:
    """Our scripted policy's source file, which the probe loads by path inside the reference venv."""
    from irlbench.tasks.xmagical import controller

    return Path(controller.__file__).resolve()


# --- the reference venv ---------------------------------------------------------------------------------------


def reference_venv(venv: Path | None = None) -> Path:
    """The reference venv's folder: ``venv``, else ``$IRLBENCH_XMAGICAL_REF_VENV``, else ``DEFAULT_VENV``."""
    return Path(venv or os.environ.get(VENV_ENV) or DEFAULT_VENV).absolute()


def ref_python(venv: Path | None = None) -> Path | None:
    """The reference venv's python if x-magical is installed there, else None."""
    venv = reference_venv(venv)
    py = venv / "bin" / "python"
    if not py.exists() or not list((venv / "lib").glob("python*/site-packages/xmagical")):
        return None
    return py


def ensure_ref_venv(venv: Path | None = None) -> Path:
    """Create the reference venv with x-magical 0.0.4 if it is not there; return its python."""
    venv = reference_venv(venv)
    py = ref_python(venv)
    if py:
        return py
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "x-magical==0.0.4"], check=True)
    py = ref_python(venv)
    if py is None:
        raise RuntimeError(f"x-magical did not install into {venv}; try: {CREATE_HINT}")
    return py


def run_probe(request: dict, py: Path, timeout: float = 1800) -> dict:
    """Run the probe in the reference venv on ``request``; return its JSON result."""
    with tempfile.TemporaryDirectory() as tmp:
        req, res = Path(tmp) / "request.json", Path(tmp) / "result.json"
        req.write_text(json.dumps(request))
        proc = subprocess.run([str(py), str(PROBE), str(req), str(res)], capture_output=True, text=True,
                              timeout=timeout)
        if proc.returncode != 0:
            raise RuntimeError(f"reference probe failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
        return json.loads(res.read_text())


# --- our side -------------------------------------------------------------------------------------------------


def _env(emb: str, **kw):
    from irlbench.tasks.xmagical.sweep_to_top import SweepToTopEnv

    return SweepToTopEnv(emb, "standard", **kw)


def _pose(env) -> list[float]:
    b = env.world.robot.body
    return [b.position.x, b.position.y, b.angle]


def our_resets(emb: str, n: int) -> list[dict]:
    env = _env(emb)
    out = []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        out.append({"state": obs.tolist(), "robot": _pose(env), "debris": [list(p) for p in env.layout.debris]})
    return out


def our_open_loop(case: dict) -> dict:
    env = _env(case["embodiment"])
    obs, _ = env.reset(seed=0, options={"debris_poses": case["debris"]})
    poses, states = [_pose(env)], [obs.tolist()]
    for a in case["actions"]:
        obs, *_ = env.step(np.asarray(a, np.float64))
        poses.append(_pose(env))
        states.append(obs.tolist())
    return {"poses": poses, "states": states,
            "debris": [[d.body.position.x, d.body.position.y, d.body.angle] for d in env.world.debris]}


def _touching(env) -> bool:
    """Whether any of the robot's bodies (body, fingers) has a contact with a block or a wall right now."""
    robot = env.world.robot
    found: list = []
    for body in (robot.body, *robot.fingers):
        body.each_arbiter(lambda arb: found.append(arb) if arb.contact_point_set.points else None)
    return bool(found)


def contact_onset(case: dict) -> int | None:
    """The first step (1-based; pose index) after which the robot touches something in our env, else None."""
    env = _env(case["embodiment"])
    env.reset(seed=0, options={"debris_poses": case["debris"]})
    for t, a in enumerate(case["actions"], 1):
        env.step(np.asarray(a, np.float64))
        if _touching(env):
            return t
    return None


CONTACT_CASES = 32
"""Sequences per embodiment in check 2b (8 with ``--quick``)."""
CONTACT_STEPS = 40
CONTACT_WINDOW = 16
"""Check 2b compares every step from the first contact to 16 steps after it (the sequences are 40 steps, 5 s)."""
CONTACT_STYLES = ("row", "scattered", "press", "wall")


def _contact_actions(rng: np.random.Generator, dim: int, style: str) -> np.ndarray:
    """Segments of 2-7 steps: drives with a turn offset, turns on the spot, and (``press``) long straight pushes."""
    a = np.zeros((CONTACT_STEPS, dim))
    t = 0
    if style == "press":  # turn a little, then drive on into whatever is ahead (or behind) and keep pressing
        k = int(rng.integers(2, 5))
        a[:k, 0], a[:k, 1] = rng.uniform(-0.1, 0.2), rng.uniform(-0.8, 0.8)
        a[k:, 0] = rng.choice([-1.0, 1.0], p=[0.25, 0.75]) * rng.uniform(0.5, 1.0)
        a[k:, 1] = rng.uniform(-0.08, 0.08, CONTACT_STEPS - k)
        t = CONTACT_STEPS
    while t < CONTACT_STEPS:
        n = int(rng.integers(2, 8))
        if rng.random() < 0.4:  # turn on the spot (or nearly)
            speed, turn = rng.uniform(-0.15, 0.3), rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.5)
        else:  # drive, turning as it goes
            speed, turn = rng.uniform(0.4, 1.0), rng.uniform(-0.5, 0.5)
        a[t:t + n, 0], a[t:t + n, 1] = speed, turn
        t += n
    if dim == 3:  # the gripper opens and closes at random, segment by segment
        for t0 in range(0, CONTACT_STEPS, 5):
            a[t0:t0 + 5, 2] = rng.uniform(-1, 1)
    return a


def _contact_layout(rng: np.random.Generator, env, style: str) -> list[list[float]]:
    """Block poses: a TestLayout row (``row``, ``press``), blocks anywhere ahead at any angle (``scattered``), or
    blocks against the arena's walls (``wall``), drawn again until no block overlaps the robot or another block."""
    from irlbench.tasks.xmagical import entities as E

    while True:
        if style in ("row", "press"):
            env.reset(seed=int(rng.integers(1 << 30)))
            return [list(p) for p in env.layout.debris]
        if style == "scattered":
            deb = [[rng.uniform(-0.9, 0.9), rng.uniform(-0.3, 0.6), rng.uniform(-np.pi, np.pi)] for _ in range(3)]
        else:
            edge = E.ARENA_HALF - 0.12
            deb = [[rng.uniform(-0.9, 0.9), edge, 0.0], [-edge, rng.uniform(-0.9, 0.3), 0.0],
                   [edge, rng.uniform(-0.9, 0.3), rng.uniform(-0.3, 0.3)]]
        xy = np.array([d[:2] for d in deb])
        apart = min(np.hypot(*(xy[i] - xy[j])) for i in range(3) for j in range(i)) > 0.36
        env.reset(seed=0, options={"debris_poses": deb})
        left, bottom, right, top = env.world.agent_bb()
        clear = all(b[0] > right + 0.02 or b[2] < left - 0.02 or b[1] > top + 0.02 or b[3] < bottom - 0.02
                    for b in (d.bb() for d in env.world.debris))
        if apart and clear:
            return [[float(v) for v in d] for d in deb]


def make_contact_cases(n_per_emb: int, seed: int = 21) -> list[dict]:
    """``n_per_emb`` seeded sequences per embodiment, styles in turn, each kept only if the robot touches a block or
    a wall early enough in our env that 16 steps of contact history follow (``onset`` holds that step)."""
    from irlbench.tasks.xmagical import entities as E

    rng = np.random.default_rng(seed)
    out = []
    for emb in EMBS:
        dim = E.EMBODIMENTS[emb].action_dim
        env = _env(emb)
        k = 0
        while sum(c["embodiment"] == emb for c in out) < n_per_emb:
            style = CONTACT_STYLES[k % len(CONTACT_STYLES)]
            k += 1
            case = {"embodiment": emb, "kind": style, "debris": _contact_layout(rng, env, style),
                    "actions": _contact_actions(rng, dim, style).tolist()}
            onset = contact_onset(case)
            if onset is not None and onset + CONTACT_WINDOW <= CONTACT_STEPS:
                out.append({**case, "onset": onset})
    return out


def compare_contact(cases: list[dict], ref_results: list[dict]) -> dict:
    """Per embodiment: per sequence, the worst robot position and heading (cos, sin) error over the contact window
    (the step contact begins and the 16 after it) and over the whole sequence, and the blocks' worst error."""
    rows: dict = {}
    for case, ref in zip(cases, ref_results):
        ours = our_open_loop(case)
        pa, pb = np.array(ours["poses"]), np.array(ref["poses"])
        pos = np.hypot(*(pa[:, :2] - pb[:, :2]).T)
        head = np.maximum(np.abs(np.cos(pa[:, 2]) - np.cos(pb[:, 2])), np.abs(np.sin(pa[:, 2]) - np.sin(pb[:, 2])))
        w = slice(case["onset"], case["onset"] + CONTACT_WINDOW + 1)
        deb = float(np.hypot(*(np.array(ours["debris"])[:, :2] - np.array(ref["debris"])[:, :2]).T).max())
        rows.setdefault(case["embodiment"], []).append(
            (float(pos[w].max()), float(head[w].max()), float(pos.max()), float(head.max()), deb, case["kind"]))
    return rows


def our_policy(case: dict) -> float:
    from irlbench.tasks.xmagical.controller import Sweeper, SweepParams

    env = _env(case["embodiment"])
    env.reset(seed=0, options={"debris_poses": case["debris"]})
    sweeper = Sweeper(case["embodiment"], SweepParams(**case.get("params", {})))
    info = {"score": 0.0}
    for _ in range(case["horizon"]):
        *_, info = env.step(sweeper.act(env.scene()))
    return float(info["score"])


def our_render(case: dict) -> np.ndarray:
    env = _env(case["embodiment"], render_mode="rgb_array", image_size=384)
    env.reset(seed=0, options={"debris_poses": case["debris"]})
    for a in case["actions"]:
        env.step(np.asarray(a, np.float64))
    return env.render()


def our_speed(emb: str, steps: int, frame_views: tuple[str, ...] = (), image_size: int = 84) -> float:
    """Env steps/s of ``make_env`` (TimeLimit included) with uniform random actions, resets included."""
    from irlbench.tasks.xmagical.sweep_to_top import SweepToTopTask

    task = SweepToTopTask()
    env = task.make_env(task.resolve(f"xmagical/sweep-to-top:{emb}"), frame_views=frame_views, image_size=image_size)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        *_, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


# --- the cases ------------------------------------------------------------------------------------------------


def make_cases(quick: bool = False) -> dict:
    rng = np.random.default_rng(2024)
    from irlbench.tasks.xmagical import entities as E

    n_ol, n_pol = (6, 8) if quick else (20, 30)
    out: dict = {"open_loop": [], "policy": [], "render": []}
    far = [[-0.8, 0.95, 0.0], [0.16, 0.95, 0.0], [0.64, 0.95, 0.0]]  # blocks parked in the goal band
    for emb in EMBS:
        dim = E.EMBODIMENTS[emb].action_dim
        env = _env(emb)
        for _ in range(n_ol):
            # free space: slow random motion that stays well below the parked blocks
            a = rng.uniform(-1, 1, (24, dim))
            a[:, 0] = rng.uniform(-0.3, 0.3, 24)
            out["open_loop"].append({"embodiment": emb, "kind": "free", "debris": far, "actions": a.tolist()})
        for k in range(n_ol):
            # contact: drive up into a TestLayout row while turning at random
            env.reset(seed=1000 + k)
            a = rng.uniform(-1, 1, (24, dim))
            a[:, 0] = rng.uniform(0.4, 1.0, 24)
            a[:, 1] *= 0.05
            out["open_loop"].append({"embodiment": emb, "kind": "contact",
                                     "debris": [list(p) for p in env.layout.debris], "actions": a.tolist()})
        for k in range(n_pol):
            env.reset(seed=k)
            out["policy"].append({"embodiment": emb, "debris": [list(p) for p in env.layout.debris],
                                  "horizon": E.EMBODIMENTS[emb].horizon})
        for k in range(3):
            env.reset(seed=500 + k)
            turn = rng.uniform(-1, 1, (6, dim))
            turn[:, 0] = rng.uniform(-0.2, 0.3, 6)
            out["render"].append({"embodiment": emb, "debris": [list(p) for p in env.layout.debris],
                                  "actions": [] if k == 0 else turn.tolist()})
    out["contact"] = make_contact_cases(8 if quick else CONTACT_CASES)
    return out


# --- comparisons ----------------------------------------------------------------------------------------------


def compare_resets(ours: dict, ref: dict) -> tuple[list[str], bool]:
    from scipy import stats

    lines = ["| embodiment | robot pose equal | block y mean (ours / ref) | y std (ours / ref) | KS p | "
             "slot-use chi2 p | pass |", "|---|---|---|---|---|---|---|"]
    ok = True
    for emb in EMBS:
        a, b = ours[emb], ref[emb]
        robot = all(np.allclose(x["robot"], y["robot"]) for x, y in zip(a, b))
        ya = np.array([r["debris"][0][1] for r in a])
        yb = np.array([r["debris"][0][1] for r in b])
        ks = stats.ks_2samp(ya, yb).pvalue
        slots = (-0.8, -0.32, 0.16, 0.64)

        def counts(rows, slots=slots):
            c = np.zeros((3, 4))
            for r in rows:
                for i, p in enumerate(r["debris"]):
                    c[i, int(np.argmin([abs(p[0] - s) for s in slots]))] += 1
            return c

        ca, cb = counts(a), counts(b)
        chi = stats.chi2_contingency(np.stack([ca.ravel(), cb.ravel()]) + 0.5).pvalue
        line_ok = robot and ks > 0.01 and chi > 0.01
        ok &= line_ok
        lines.append(f"| {emb} | {'yes' if robot else 'NO'} | {ya.mean():.3f} / {yb.mean():.3f} | "
                     f"{ya.std():.3f} / {yb.std():.3f} | {ks:.2f} | {chi:.2f} | {'PASS' if line_ok else 'FAIL'} |")
    return lines, ok


def compare_state_function(cases: list[dict], ref_results: list[dict]) -> float:
    """Max |state difference| right after reset on the same layouts (the state function itself)."""
    worst = 0.0
    for case, ref in zip(cases, ref_results):
        ours = our_open_loop({**case, "actions": []})
        worst = max(worst, float(np.abs(np.array(ours["states"][0]) - np.array(ref["states"][0])).max()))
    return worst


def compare_open_loop(cases: list[dict], ref_results: list[dict]) -> dict:
    rows: dict = {}
    for case, ref in zip(cases, ref_results):
        ours = our_open_loop(case)
        pa, pb = np.array(ours["poses"]), np.array(ref["poses"])
        pos = float(np.hypot(*(pa[:, :2] - pb[:, :2]).T).max())
        ang = float(np.abs(np.angle(np.exp(1j * (pa[:, 2] - pb[:, 2])))).max())
        deb = float(np.hypot(*(np.array(ours["debris"])[:, :2] - np.array(ref["debris"])[:, :2]).T).max())
        st = float(np.abs(np.array(ours["states"]) - np.array(ref["states"])).max())
        rows.setdefault((case["embodiment"], case["kind"]), []).append((pos, ang, deb, st))
    return rows


_CLASSES = None


def _classes():
    global _CLASSES
    if _CLASSES is None:
        from irlbench.tasks.xmagical import entities as E

        robot = [E.ROBOT_FILL, E.ROBOT_LINE, E.FINGER_FILL, E.PUPIL]
        debris = [c for pair in E.DEBRIS_COLORS.values() for c in pair]
        _CLASSES = {"robot": np.array(robot), "debris": np.array(debris)}
    return _CLASSES


def _mask(img: np.ndarray, colors: np.ndarray, region: np.ndarray | None = None) -> np.ndarray:
    m = (img[:, :, None, :] == colors[None, None]).all(-1).any(-1)
    return m if region is None else m & region


def compare_render(cases: list[dict], frames: np.ndarray) -> list[tuple]:
    out = []
    inside = np.zeros((384, 384), bool)
    inside[8:378, 8:378] = True  # the robot's grey is also the arena line's: compare inside the arena
    for case, ref in zip(cases, frames):
        ours = our_render(case)
        agree = float((ours == ref).all(-1).mean())
        row = [case["embodiment"], "reset" if not case["actions"] else f"after {len(case['actions'])} steps", agree]
        for colors in _classes().values():
            ma, mb = _mask(ours, colors, inside), _mask(ref, colors, inside)
            iou = (ma & mb).sum() / max((ma | mb).sum(), 1)
            ca = np.argwhere(ma).mean(0) if ma.any() else np.zeros(2)
            cb = np.argwhere(mb).mean(0) if mb.any() else np.zeros(2)
            row += [float(iou), float(np.hypot(*(ca - cb)))]
        out.append(tuple(row))
    return out


# --- the report -----------------------------------------------------------------------------------------------

TOL = {
    "free_pos": 1e-4, "free_ang": 1e-3, "contact_pos_median": 0.05, "contact_worst": 0.05, "score": 0.1,
    "pixels": 0.97,
    "iou_robot": 0.8, "iou_blocks": 0.95, "centroid": 2.0, "state_fn": 1e-5,
}


def report_folder(out: Path) -> Path:
    """``out``, created if missing; a ConfigError naming it if it cannot be (checked before minutes of work)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot write the agreement report into {out}: {e.strerror or e}; "
                          "pass --out a writable folder") from e
    if not os.access(out, os.W_OK):
        raise ConfigError(f"cannot write the agreement report into {out}: not writable; pass --out a writable folder")
    return out


def write_report(sections: list[str], out: Path) -> Path:
    """Write the report's sections as ``out/xmagical.md``; returns its path."""
    path = report_folder(out) / REPORT_NAME
    path.write_text("\n".join(sections) + "\n")
    return path


def add_arguments(parser: argparse.ArgumentParser, default_out: Path | None = None) -> argparse.ArgumentParser:
    """The agreement's options, shared by ``irlbench agreement xmagical`` and ``python -m`` this module.

    Without ``default_out``, ``--out`` is required: the caller always names where the report goes.
    """
    where = f"(default: {default_out}, relative to the current directory)" if default_out else "(required)"
    parser.add_argument("--out", type=Path, default=default_out, required=default_out is None,
                        help=f"folder to write {REPORT_NAME} into {where}")
    parser.add_argument("--venv", type=Path, default=None,
                        help=f"reference venv, made if missing (default: ${VENV_ENV}, else ./{DEFAULT_VENV})")
    parser.add_argument("--quick", action="store_true", help="fewer cases (a smoke run)")
    parser.add_argument("--resets", type=int, default=1000, help="seeded resets per embodiment on each side")
    parser.add_argument("--speed-steps", type=int, default=1500, help="env steps per speed measurement")
    return parser


def run_agreement(out: Path, venv: Path | None = None, quick: bool = False, resets: int = 1000,
                  speed_steps: int = 1500) -> tuple[Path, bool]:
    """Measure both implementations, write ``out/xmagical.md``; returns its path and whether every check passed."""
    report_folder(out)
    py = ensure_ref_venv(venv)
    cases = make_cases(quick)
    n_resets = 60 if quick else resets
    with tempfile.TemporaryDirectory() as tmp:
        frames_path = str(Path(tmp) / "frames.npz")
        request = {
            "resets": {"embodiments": list(EMBS), "n": n_resets},
            "open_loop": {"cases": cases["open_loop"]},
            "contact": {"cases": cases["contact"]},
            "policy": {"cases": cases["policy"], "controller_path": str(controller_path())},
            "render": {"cases": cases["render"], "frames_path": frames_path},
        }
        t0 = time.perf_counter()
        ref = run_probe(request, py)
        probe_s = time.perf_counter() - t0
        ref_frames = np.load(frames_path)["frames"]
    # Speed last and alone, each side in turn on the same machine (2 shared cores: the numbers move with load).
    # Each rate is the best of a few runs (2 for the original, 3 for ours), which is the least disturbed.
    speed_ref, speed_ours = {}, {}
    for emb in ("gripper", "longstick"):
        runs = [run_probe({"speed": {"embodiment": emb, "steps": speed_steps}}, py)["speed"] for _ in range(2)]
        speed_ref[emb] = {k: max(r[k] for r in runs) for k in runs[0]}
        speed_ours[emb] = {
            "state": max(our_speed(emb, 4 * speed_steps) for _ in range(3)),
            "pixels384": max(our_speed(emb, speed_steps, ("allocentric",), 384) for _ in range(3)),
            "pixels112": max(our_speed(emb, speed_steps, ("allocentric",), 112) for _ in range(3))}

    ok = True
    sec: list[str] = [
        "# X-MAGICAL SweepToTop: agreement with the original",
        "",
        f"Generated by `{COMMAND}` (do not edit by hand). Ours: `tasks/xmagical` on "
        f"pymunk {__import__('pymunk').version} and gymnasium {__import__('gymnasium').__version__}; reference: "
        f"x-magical {ref['versions']['xmagical']} on pymunk {ref['versions']['pymunk']}, gym "
        f"{ref['versions']['gym']}, in its own venv. Machine: {platform.machine()}, {os.cpu_count()} cores "
        f"(shared), Python {platform.python_version()}. Reference probe time: {probe_s:.0f} s.",
        "",
        "Both envs are TestLayout (`SweepToTop-<Emb>-State-Allo-TestLayout-v0`), i.e. our `standard` variant. "
        "Layouts are imposed on the original through its own block factory (`_make_shape` is given the poses during "
        "`reset`), so its blocks enter the physics space where they start, as in any of its resets.",
        "",
        "## 1. Reset-state distributions",
        "",
        f"{n_resets} seeded resets per embodiment on each side (different RNG streams, so compared as "
        "distributions). Tolerance: robot start pose identical; two-sample KS test on the common block y and a "
        "chi-square test on which slot each block takes, both p > 0.01 (at this sample size a shift of the y "
        "range by 0.03 or a slot bias of 5 points would be caught). The layout does not depend on the "
        "embodiment in either implementation, so the rows repeat the same draws; the robot pose is checked "
        "per embodiment.",
        "",
    ]
    lines, good = compare_resets({emb: our_resets(emb, n_resets) for emb in EMBS}, ref["resets"])
    ok &= good
    sec += lines
    free = [(c, r) for c, r in zip(cases["open_loop"], ref["open_loop"]) if c["kind"] == "free"]
    state_fn = compare_state_function([c for c, _ in free], [r for _, r in free])
    ok &= state_fn <= TOL["state_fn"]
    verdict = "PASS" if state_fn <= TOL["state_fn"] else "FAIL"
    sec += ["", f"State function on equal layouts (robot, blocks, fingers set the same): max |difference| = "
            f"{state_fn:.2e} (tolerance {TOL['state_fn']:.0e}, float32 rounding). {verdict}.",
            "", "## 2. Robot pose after identical open-loop actions", "",
            "24 steps (3 s) per sequence, the same actions in both. *free*: blocks parked in the goal band, slow "
            "random driving and turning (no contact); *contact*: driving up into a TestLayout row. Errors are the "
            "largest over the sequence. Tolerances: free space, position 1e-4 and heading 1e-3 rad (the joints "
            "and the solver are the same Chipmunk formulation, so only floating-point differences remain); with "
            "contacts, median final block/robot position error 0.05 (contact resolution differs between Chipmunk "
            "in pymunk 5.6 and 7.3, and pushing amplifies small differences; the statistical checks 1, 3 and 4 "
            "are what must agree there).", "",
            "| embodiment | kind | n | robot pos err (median / max) | heading err rad (median / max) | "
            "block pos err at end (median / max) | pass |", "|---|---|---|---|---|---|---|"]
    for (emb, kind), rows in compare_open_loop(cases["open_loop"], ref["open_loop"]).items():
        r = np.array(rows)
        if kind == "free":
            good = r[:, 0].max() <= TOL["free_pos"] and r[:, 1].max() <= TOL["free_ang"]
        else:
            good = np.median(r[:, 0]) <= TOL["contact_pos_median"] and np.median(r[:, 2]) <= TOL["contact_pos_median"]
        ok &= bool(good)
        sec.append(f"| {emb} | {kind} | {len(r)} | {np.median(r[:, 0]):.2e} / {r[:, 0].max():.2e} | "
                   f"{np.median(r[:, 1]):.2e} / {r[:, 1].max():.2e} | {np.median(r[:, 2]):.2e} / "
                   f"{r[:, 2].max():.2e} | {'PASS' if good else 'FAIL'} |")
    n_contact = len(cases["contact"]) // len(EMBS)
    sec += ["", "### 2b. Contact, step by step", "",
            f"{n_contact} seeded open-loop sequences per embodiment, {CONTACT_STEPS} steps each, in four styles in "
            "turn: *row* (a TestLayout row; drives with a turn offset alternate with turns on the spot), "
            "*scattered* (blocks anywhere ahead at any angle, same kind of actions), *press* (a short turn, then a "
            "long push forward or backward into the row or a wall, nearly straight) and *wall* (blocks against the "
            "walls, turns and drives). The gripper opens and closes at random. A sequence is kept only if the robot "
            f"(body or fingers) touches a block or a wall in our env early enough that {CONTACT_WINDOW} steps "
            "follow; both envs start from the same layout, built with the blocks in place (the original's own "
            "block factory is given the poses), and take the same actions. Errors are compared at every step from "
            f"the one where contact begins to {CONTACT_WINDOW} steps after it; the table gives the **worst** step "
            "of the worst sequence (robot position, and heading as the larger of |d cos|, |d sin|), also over the "
            "whole sequence, and how many sequences agree to 1e-6 all along.",
            "",
            f"Tolerance: {TOL['contact_worst']} on both, at every step of the window of every sequence. Why this "
            "and not zero: both engines run the same Chipmunk 7 solver with the same bodies, joints, shapes "
            "(vertex order included), frictions, slop, iterations and step, so free motion agrees to 1e-15 "
            "(check 2) and most contact sequences agree to round-off too. But the two builds (pymunk 5.6 and 7.3) "
            "round differently in the last bit, and a few discrete choices in Chipmunk turn on exact ties: the "
            "bounding-volume tree's insertion cost (three equal blocks on one line tie), which decides which shape "
            "of a colliding pair comes first, and so the order of the pair's two contact points in the "
            "sequential-impulse solver. With 10 iterations the solver does not converge, so a reversed order "
            "splits one substep's impulse differently, by about 1% of a push; pushing amplifies it, a few "
            "millimetres a second (the worst seen in development: 0.023 in heading within 16 steps, one wall "
            "sequence of the medium stick). 0.05 is twice that and a quarter of the robot's radius, and it "
            "catches what issue 21 was about: with the blocks moved into place after the original's reset (how "
            "this tool imposed layouts before), its tree is built around other poses, pairs come out the other "
            "way round, and the gripper's heading parts by 0.25 within 16 steps on these sequences; without the "
            "finger motors' dead band only 10 of 32 gripper sequences agree to 1e-6 (29 with it).", "",
            "| embodiment | n | worst pos err, contact window | worst heading err, contact window | "
            "worst pos / heading err, whole sequence | block pos err at end (max) | equal to 1e-6 | pass |",
            "|---|---|---|---|---|---|---|---|"]
    for emb, rows in compare_contact(cases["contact"], ref["contact"]).items():
        r = np.array([row[:5] for row in rows])
        good = r[:, 0].max() <= TOL["contact_worst"] and r[:, 1].max() <= TOL["contact_worst"]
        ok &= bool(good)
        same = int(np.sum((r[:, 2] < 1e-6) & (r[:, 3] < 1e-6)))
        sec.append(f"| {emb} | {len(r)} | {r[:, 0].max():.2e} | {r[:, 1].max():.2e} | {r[:, 2].max():.2e} / "
                   f"{r[:, 3].max():.2e} | {r[:, 4].max():.2e} | {same}/{len(r)} | {'PASS' if good else 'FAIL'} |")
    sec += ["", "## 3. Score of the same scripted policy", "",
            "The scripted controller (`tasks/xmagical/controller.py`, default `SweepParams`, deterministic) runs "
            "closed-loop in both envs on the same layouts for the full horizon; the final score is the "
            "fraction of blocks inside the goal. Tolerance: |mean difference| <= 0.1 (with 30 layouts the "
            "standard error of a paired difference is about 0.04-0.06 when a third of episodes differ).", "",
            "| embodiment | layouts | mean final score (ours / ref) | same score | pass |", "|---|---|---|---|---|"]
    pol = {}
    for case, rs in zip(cases["policy"], ref["policy"]):
        pol.setdefault(case["embodiment"], []).append((our_policy(case), rs))
    for emb, rows in pol.items():
        r = np.array(rows)
        good = abs(r[:, 0].mean() - r[:, 1].mean()) <= TOL["score"]
        ok &= bool(good)
        sec.append(f"| {emb} | {len(r)} | {r[:, 0].mean():.3f} / {r[:, 1].mean():.3f} | "
                   f"{np.mean(np.isclose(r[:, 0], r[:, 1])):.0%} | {'PASS' if good else 'FAIL'} |")
    sec += ["", "## 4. Rendered layout (384 x 384, allocentric)", "",
            "Our numpy rasteriser against the original's frames of the same state (a reset layout, and after a "
            "few free-space steps so that the robot is turned). Tolerances: exact-colour pixel agreement >= 97% "
            "(edges may differ by a pixel: the original's rasteriser rounds differently); per-object pixel "
            "IoU >= 0.95 for the blocks and >= 0.8 for the robot (one pixel of disagreement all along the "
            "outline of the short stick, 51 x 17 px, already costs 0.15; the robot class also holds the pupils, "
            "whose offsets differ by a pixel); centroid distance <= 2 px.",
            "", "| embodiment | state | pixels equal | robot IoU | robot centroid px | blocks IoU | "
            "blocks centroid px | pass |", "|---|---|---|---|---|---|---|---|"]
    for row in compare_render(cases["render"], ref_frames):
        emb, what, agree, r_iou, r_c, d_iou, d_c = row
        good = (agree >= TOL["pixels"] and r_iou >= TOL["iou_robot"] and d_iou >= TOL["iou_blocks"]
                and max(r_c, d_c) <= TOL["centroid"])
        ok &= bool(good)
        sec.append(f"| {emb} | {what} | {agree:.2%} | {r_iou:.3f} | {r_c:.2f} | {d_iou:.3f} | {d_c:.2f} | "
                   f"{'PASS' if good else 'FAIL'} |")
    sec += ["", "## 5. Speed (env steps/s, same run, same machine)", "",
            "Uniform random actions, resets included; each rate is the best of 2 (original) or 3 (ours) runs. "
            "Original: its State env (which still draws a 384 x 384 "
            "frame every step) and its Pixels env (384 x 384). Ours: `make_env` with no frames (state only, "
            "nothing drawn) and with `frame_views=('allocentric',)` at 384 and 112. Targets: state >= 10x the "
            "original's State env; pixels at 384 >= 2x its Pixels env; 112 faster still. The cores are shared "
            "with other work, so single numbers move by +-30%; the ratios are what the benchmark "
            "(`tests/benchmarks/test_bench_xmagical.py`) also checks.", "",
            "| embodiment | ref State | ref Pixels | ours state | ours 384 | ours 112 | state ratio | 384 ratio | "
            "112 ratio | pass |", "|---|---|---|---|---|---|---|---|---|---|"]
    for emb in ("gripper", "longstick"):
        rs, ro = speed_ref[emb], speed_ours[emb]
        r_state, r384 = ro["state"] / rs["state"], ro["pixels384"] / rs["pixels"]
        r112 = ro["pixels112"] / rs["pixels"]
        good = r_state >= 10 and r384 >= 2 and ro["pixels112"] > ro["pixels384"]
        ok &= bool(good)
        verdict = "PASS" if good else "FAIL"
        sec.append(f"| {emb} | {rs['state']:.0f} | {rs['pixels']:.0f} | {ro['state']:.0f} | {ro['pixels384']:.0f} | "
                   f"{ro['pixels112']:.0f} | {r_state:.1f}x | {r384:.1f}x | {r112:.1f}x | {verdict} |")
    sec += ["", "## Known differences from the original", "",
            "* Physics: pymunk 7 (Chipmunk 7) instead of 5.6; same bodies, masses, moments, frictions, joints, "
            "solver iterations (10), slop (0.01), 8 Hz x 10 substeps. The pupils' damped rotary springs are given "
            "an unlimited max force: the original sets 0.001, which its Chipmunk ignores for springs while "
            "pymunk 7 honours it, so unlimited reproduces the original's turning (check 2).",
            "* Observation bounds: the original declares [-1, 1] and does not clip; ours declares the true ranges "
            "(positions [-1.1, 1.1], distances [0, 1.1]) so that the gymnasium checker holds.",
            "* Rendering: a numpy rasteriser (no pyglet/OpenGL), hard-edged as the original; frames at any size "
            "(the original: 384 only). Pupils are drawn where their bodies point.",
            "* Episode end: truncation by gymnasium's TimeLimit (100 steps, 50 for the long stick) instead of the "
            "old gym `done`; no early termination in either.",
            "* `info`: the irlbench contract (`score`, `success`, `env_reward`, `boxes`, `frames`) instead of "
            "`eval_score`; `score` equals the original's `eval_score`.",
            "* Diverse (GraphIRL appendix C.2) is not in x-magical 0.0.4 and is not compared here.", "",
            f"Overall: {'PASS' if ok else 'FAIL'}."]
    return write_report(sec, out), ok


def main(argv: list[str] | None = None) -> int:
    args = add_arguments(argparse.ArgumentParser(prog="python -m irlbench.tools.xmagical_agreement",
                                                 description=__doc__.split("\n")[0])).parse_args(argv)
    try:
        path, ok = run_agreement(args.out, args.venv, args.quick, args.resets, args.speed_steps)
    except ConfigError as e:
        print(f"xmagical_agreement: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
