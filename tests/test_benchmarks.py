"""The study layer's bookkeeping (benchmarks/): what a page says about the commands behind its runs."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path[:0] = [str(BENCHMARKS / "pages"), str(BENCHMARKS / "measure"), str(BENCHMARKS)]  # the three wings

import records  # noqa: E402

import common  # noqa: E402
import grid  # noqa: E402


def test_provenance_lists_each_stored_command_with_its_commit_and_counts_the_older_runs() -> None:
    records = [
        {"command": "python benchmarks/ablation.py --seeds 0", "commit": "abc1234"},
        {"command": "python benchmarks/ablation.py --seeds 0", "commit": "abc1234"},
        {"command": "python benchmarks/ablation.py --seeds 1", "commit": "def5678", "dirty": True},
        {"seed": 2},
    ]
    assert common.provenance(records, "her.sh") == [
        "- `python benchmarks/ablation.py --seeds 0` at commit `abc1234`: 2 runs",
        "- `python benchmarks/ablation.py --seeds 1` at commit `def5678` with uncommitted edits: 1 run",
        "- 1 run recorded before each record stored its command; their commands: her.sh",
    ]
    assert common.provenance(records[:1]) == ["- `python benchmarks/ablation.py --seeds 0` at commit `abc1234`: 1 run"]


def test_changed_hyperparams_names_each_key_the_job_now_resolves_otherwise(tmp_path: Path) -> None:
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"hyperparams": {"learning_rate": 0.001, "policy_kwargs": {"net_arch": [64, 64]}}}))
    same = {"hyperparams": {"learning_rate": 0.001, "policy_kwargs": {"net_arch": (64, 64)}, "callback": object()}}
    assert grid.changed_hyperparams(same, path) == ""  # compared as stored: JSON types, tuples as lists
    other = {"hyperparams": {"learning_rate": 0.0003, "gamma": 0.9, "policy_kwargs": {"net_arch": [64, 64]}}}
    assert grid.changed_hyperparams(other, path) == "gamma: None -> 0.9, learning_rate: 0.001 -> 0.0003"
    path.write_text(json.dumps({"curve": []}))  # a record from before hyperparameters were stored: nothing to compare
    assert grid.changed_hyperparams(other, path) == ""


def test_a_grid_run_stopped_mid_run_resumes_from_its_checkpoint(tmp_path: Path, monkeypatch) -> None:
    import jobs

    from sb3_hybrid_ddpg import callbacks

    job = {**jobs.job("Pendulum-v1", "ddpg_ranked", 0, smoke=True), "folder": str(tmp_path)}
    (tmp_path / "Pendulum-v1").mkdir()
    real, calls = callbacks.evaluate, []

    def interrupted_once(*args, **kwargs):  # Ctrl-C in the second test: train_run writes a checkpoint at its step
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(callbacks, "evaluate", interrupted_once)  # the grid's periodic test (PeriodicEvaluation)
    with pytest.raises(KeyboardInterrupt):
        grid.train_curve(dict(job))
    assert [c["timesteps"] for c in json.loads((tmp_path / f"{job['name']}.json").read_text())["curve"]] == [100]
    record = grid.train_curve(dict(job))  # what Ray's retry does: the same job again
    assert record["resumed_from"] == [200]
    assert [c["timesteps"] for c in record["curve"]] == [100, 200, 300]  # the interrupted test is made up for
    times = [c["train_s"] for c in record["curve"]]
    assert times == sorted(times) and record["buffer_class"] == "RewardRankedReplayBuffer"
    steps = [episode["t"] for episode in record["episodes"]]
    assert steps == sorted(steps) and len(steps) == len(set(steps))  # each episode once, across the two parts


def test_a_grid_run_with_an_episode_budget_stops_and_is_tested_there_with_the_runs_own_episode_log(tmp_path) -> None:
    import jobs

    job = jobs.job("Pendulum-v1", "ddpg", 0, smoke=True)  # 200-step episodes, a budget of 300 steps
    job["config"] = {**job["config"], "episodes": 1}
    record = grid.train_curve(job)
    assert [c["timesteps"] for c in record["curve"]] == [100, 200] and record["config"]["checkpoints"][-1] == 200
    assert record["episodes"] == [records.episode(200, 200, None, record["episodes"][0]["r"])]
    assert record["episodes"][0]["r"] < 0  # Pendulum's return, as its Monitor logged it


def test_a_grid_run_records_every_constant_of_the_ranked_her_buffer_it_built(tmp_path: Path) -> None:
    import jobs

    job = jobs.job("KukaReachGoal-v0", "ddpg_her_ranked:priority_weight=0.25", 0, smoke=True)
    (tmp_path / "KukaReachGoal-v0").mkdir()
    record = grid.train_curve({**job, "folder": str(tmp_path)})
    assert record["buffer_class"] == "EpisodeRankedHerReplayBuffer"
    kept = {k: record["buffer_kwargs"][k] for k in ("priority_weight", "fractions_of", "drop_fraction", "score")}
    assert kept == {"priority_weight": 0.25, "fractions_of": "episodes", "drop_fraction": 0.1, "score": "return"}


def _record(method: str, seed: int, successes: list[float], **extra) -> dict:
    steps = [1000 * (i + 1) for i in range(len(successes))]
    curve = [
        {"timesteps": t, "success_rate": s, "mean_return": -s, "wall_s": t / 100, "train_s": t / 200, "episodes": 20}
        for t, s in zip(steps, successes, strict=True)
    ]
    episodes = [records.episode(10 * (i + 1), 10, 1.0, -1.0) for i in range(50)]
    config = {"timesteps": steps[-1], "eval_every": 1000, "eval_episodes": 20, "checkpoint_episodes": 100}
    config["checkpoints"] = steps[-3:]
    return {
        "schema": records.SCHEMA, "method": method, "algo": "ddpg", "seed": seed, "curve": curve, "episodes": episodes,
        "config": config, "hyperparams": {"learning_rate": 0.001}, "finished": True, **extra,
    }  # fmt: skip


def test_the_ablation_page_reports_the_records_and_their_commands(tmp_path: Path, monkeypatch) -> None:
    import ablation_pages
    import page_kit

    folder = tmp_path / "study"
    folder.mkdir()
    meta_config = {"timesteps": 4000, "eval_every": 1000, "eval_episodes": 20}
    (folder / "meta.json").write_text(json.dumps({**common.run_metadata(), "config": meta_config, "methods": []}))
    stored = {"command": "python benchmarks/ablation.py --name study", "commit": "abc1234"}
    runs = [
        _record("ranked", 0, [0.5, 1.0, 1.0, 1.0], **stored),
        _record("ranked", 1, [0.2, 0.6, 0.96, 0.9], **stored),
        _record("original", 0, [0.1, 0.2, 0.3, 0.4], **stored),
        _record("original", 1, [0.1, 0.3, 0.5, 0.7]),  # recorded before commands were stored
    ]
    for record in runs:
        records.save((folder / f"{record['method']}_seed{record['seed']}.json"), record)
    monkeypatch.setattr(page_kit, "RESULTS", tmp_path)
    monkeypatch.setattr(page_kit, "IMG", tmp_path)
    text = "\n".join(ablation_pages.ablation_section([], "study"))
    # Means ± std over the seeds at the three checkpoints; the final column's IQM; reaching 95 % and its medians.
    assert "| ranked | " in text and "| 80.0 % ± 20.0 % | 98.0 % ± 2.0 % | 95.0 % ± 5.0 % |" in text
    assert "| 2/2, 2500 steps, 12 s |" in text  # first at >= 95 %: 2,000 and 3,000 steps, 10 s and 15 s
    assert "| original | " in text and "| 0/2, — steps, — |" in text
    assert "- `python benchmarks/ablation.py --name study` at commit `abc1234`: 3 runs" in text
    assert "- 1 run recorded before each record stored its command" in text
    assert (
        text.count("Rebuilt from the records") == 1
    )  # a record without a command: the command is rebuilt, and says so
    assert (tmp_path / "study.png").is_file()


def test_the_matched_comparison_reports_steps_seconds_and_the_goals(tmp_path: Path, monkeypatch) -> None:
    import benchmarks_page
    import page_kit
    import speed_pages

    folder = tmp_path / "matched"
    folder.mkdir()
    stored = {"command": "python benchmarks/ablation.py --name matched", "commit": "abc1234"}
    curves = {
        "ranked": [[0.5, 0.96, 1.0, 1.0], [0.2, 0.6, 0.97, 0.99], [0.1, 0.96, 0.98, 1.0]],
        speed_pages.TUNED_GAMMA: [[0.96, 1.0, 1.0, 1.0], [0.3, 0.96, 1.0, 1.0], [0.2, 0.5, 0.96, 1.0]],
        "her:learning_rate=0.001": [[0.97, 1.0, 1.0, 1.0], [0.1, 0.2, 0.3, 0.4], [0.1, 0.2, 0.3, 0.5]],
        "her:train_freq=2": [[0.1, 0.96, 1.0, 1.0], [0.1, 0.2, 0.95, 1.0], [0.1, 0.96, 1.0, 1.0]],
    }
    for method, runs in curves.items():
        for seed, successes in enumerate(runs):
            record = _record(method, seed, successes, **stored)
            records.save((folder / f"{method.replace(':', '_')}_seed{seed}.json"), record)
    for name, value in (("RESULTS", tmp_path), ("IMG", tmp_path), ("DOCS", tmp_path)):
        monkeypatch.setattr(page_kit, name, value)
    summary: common.Summary = []
    text = "\n".join(speed_pages.matched_section(summary, "matched"))
    # ranked: 95 % first at 2k, 3k, 2k steps (train_s = steps / 200); the fastest HER by median seconds is train_freq=2
    # (2k, 3k, 2k: 10 s) - learning_rate=0.001 reached it once in three, so its median is never.
    assert "| `ranked` | 3 | 3/3 | 2,000 | " in text and "| 10 s | " in text
    never = "not reached by half"
    assert f"| `her:learning_rate=0.001` | 3 | 1/3 | {never} | 1,000 [1,000, 1,000] | {never} |" in text
    goal = "1.00\u00d7, goal \u2264 0.5\u00d7: not met"
    assert f"is `her:train_freq=2` (10 s against the shipped entry's 10 s: {goal})" in text
    assert "median 2,000 env steps (goal ≤ 5,000: met), 3 of 3 seeds within 4,000 (goal: all: met)" in text
    # gamma 0.92: 1k, 2k, 3k steps (median 2,000, no more than ranked's) and final 1.0 x3 against 1.0, 0.99, 1.0
    assert "`\u03b3 0.92` + tuned constants wins." in text
    assert "- `python benchmarks/ablation.py --name matched` at commit `abc1234`: 12 runs" in text
    assert (tmp_path / "matched.png").is_file()
    assert [row[2] for row in summary] == ["Against the strongest peer (matched)"] * 2
    benchmarks_page.write_fragments(speed_pages.matched_section([], "matched"))  # the body, for a page that includes it
    fragment = (tmp_path / "generated" / "matched.md").read_text()
    assert fragment.strip() in text and not fragment.startswith("#")


def test_an_override_of_gamma_under_the_native_reward_sets_the_algorithms_gamma_and_no_wrapper() -> None:
    import jobs

    from sb3_hybrid_ddpg.config import shaping_kwargs

    job = jobs.job("KukaReach-v0", "ranked:gamma=0.92,priority_weight=0.7", 0)
    assert job["hyperparams"]["gamma"] == 0.92 and job["reward_kwargs"] == {}
    assert job["hyperparams"]["replay_buffer_kwargs"]["priority_weight"] == 0.7
    potential = jobs.job("KukaReach-v0", "potential:gamma=0.9", 0)
    assert shaping_kwargs("ddpg", potential["hyperparams"])["gamma"] == 0.9  # the shaping's too (the run path's)


def test_the_summary_links_to_the_headings_mkdocs_makes() -> None:
    import page_kit

    assert page_kit.anchor("Ablation (speed_final)") == "#ablation-speed_final"
    assert page_kit.anchor("Training speed (screens)") == "#training-speed-screens"
    assert page_kit.anchor("Env throughput") == "#env-throughput"


def test_a_record_keeps_its_episodes_in_a_compressed_side_file_and_reads_back_whole(tmp_path: Path) -> None:
    import gzip

    path = tmp_path / "ranked_seed0.json"
    record = _record("ranked", 0, [0.5, 1.0])
    record["episodes"][0] = records.episode(10, 10, None, 2.5)  # an env that reports no success
    records.save(path, record)
    assert "episodes" not in json.loads(path.read_text())
    side = records.episodes_path(path)
    assert side.name == "ranked_seed0.episodes.json.gz"
    assert json.loads(gzip.decompress(side.read_bytes()))["success"][:2] == [None, 1.0]
    assert records.load(path) == record
    first = side.read_bytes()
    records.save(path, record)
    assert side.read_bytes() == first  # no timestamp in the gzip: the same record, the same bytes in git
    path.write_text(json.dumps({"episodes": [[100, 100, 1.0]], "curve": []}))
    with pytest.raises(ValueError, match="schema 1 record; this code reads schema 3"):
        records.load(path)


def test_one_method_registry_keeps_the_ablations_names_as_aliases() -> None:
    import jobs
    import tasks

    # A method is algorithm x variant (reward x buffer) x HER; the ablation's task is KukaReach-v0 or, with HER, its
    # goal form.
    assert tasks.METHODS["td3_her_ranked"] == ("td3", "ranked", True)
    assert tasks.METHODS["sac"] == ("sac", "original", False)
    kuka = jobs.registry("KukaReach-v0")
    assert kuka["ranked"] == kuka["ddpg_ranked"] == ("ddpg", "ranked", False)
    assert kuka["her"] == kuka["ddpg_her"] == ("ddpg", "original", True) and kuka["potential"][1] == "potential"
    assert "ddpg_her_safe" not in kuka and "ddpg_her_hybrid_tuned" not in kuka
    assert [jobs.job("KukaReach-v0", m, 0)["env_id"] for m in ("her", "td3_her", "ranked")] == [
        "KukaReachGoal-v0",
        "KukaReachGoal-v0",
        "KukaReach-v0",
    ]


def test_the_matched_comparisons_shipped_entry_is_the_arm_trained_as_the_yaml_entry_is_today(tmp_path, monkeypatch):
    import jobs
    import page_kit
    import speed_pages

    folder = tmp_path / "matched"
    folder.mkdir()
    today = grid.stored_hyperparams(jobs.job("KukaReach-v0", "ranked", 0)["hyperparams"])
    older = {**today, "gamma": 0.5}  # the entry as it was when "ranked" ran
    for method, hyperparams in (("ranked", older), ("ranked:gamma=0.5", today), ("her", today | {"policy": "x"})):
        record = _record(method, 0, [0.5, 0.96, 1.0, 1.0], hyperparams=hyperparams)
        records.save((folder / f"{method.replace(':', '_')}_seed0.json"), record)
    for name, value in (("RESULTS", tmp_path), ("IMG", tmp_path), ("DOCS", tmp_path)):
        monkeypatch.setattr(page_kit, name, value)
    text = "\n".join(speed_pages.matched_section([], "matched"))
    assert "the shipped entry (`ranked:gamma=0.5`) reaches 95 %" in text
    assert "The shipped entry: `ranked:gamma=0.5` (first row)." in text


def _task_record(task: str, method: str, seed: int, successes: list[float], **extra) -> dict:
    record = _record(method, seed, successes, **extra)
    record["config"]["checkpoint_episodes"] = 100
    return {**record, "task": task}


def test_the_generalization_page_judges_each_part_against_the_method_without_it(tmp_path: Path) -> None:
    import tasks

    import generalization

    folder = tmp_path / "cross_task"
    (folder / "PandaReach-v3").mkdir(parents=True)
    stored = {"command": "python benchmarks/cross_task.py --tasks PandaReach-v3", "commit": "abc1234"}
    finals = {"ddpg": [0.0, 0.1, 0.0, 0.1, 0.0], "ddpg_her": [1.0, 1.0, 0.95, 1.0, 1.0]}
    finals["ddpg_her:learning_rate=0.01"] = [0.0] * 5  # a method with overrides: on the page, judged as its name
    for method, values in finals.items():
        for seed, value in enumerate(values):
            record = _task_record("PandaReach-v3", method, seed, [0.0, 0.5 * value, value], **stored)
            records.save((folder / "PandaReach-v3" / f"{method.replace(':', '_')}_seed{seed}.json"), record)
    pilot = tmp_path / "precise_pilot" / "KukaReachPrecise"
    pilot.mkdir(parents=True)
    for seed in (0, 1):
        record = _task_record("KukaReachPrecise", "ddpg_her", seed, [0.1, 0.3 + 0.2 * seed, 0.8], **stored)
        records.save((pilot / f"ddpg_her_seed{seed}.json"), record)
    written = generalization.write(folder, tmp_path)
    text = "\n".join((written / f"generalization_{name}.md").read_text() for name in ("matrix", "status", "tasks"))
    # HER against DDPG alone: every HER seed above every DDPG seed (P = 1; p 0.009, ties among the DDPG seeds); the
    # threshold (0.9) first at the third test, 3,000 steps and 15 s.
    row = next(line for line in text.splitlines() if line.startswith("| ddpg_her | 5 |"))
    assert "| 5/5 | 3,000 | 15 |" in row and "| ddpg | +" in row and "| 1.00 | 0.009 | helped |" in row
    row = next(line for line in text.splitlines() if line.startswith("| HER (DDPG) |"))  # the "which part, when" row
    assert row.startswith("| HER (DDPG) | helped +")
    assert row.endswith("| use it on tasks like PandaReach-v3 |")  # its reading names the task, not a reward type
    assert generalization.advice({"helped": ["A"], "no clear difference": ["B"]}) == (
        "use it on tasks like A; elsewhere here it made no clear difference"
    )
    row = next(line for line in text.splitlines() if line.startswith("| ddpg_her:learning_rate=0.01 | 5 |"))
    assert "| ddpg | -3.3 points | 0.30 | 0.177 | no clear difference |" in row
    assert "- `python benchmarks/cross_task.py --tasks PandaReach-v3` at commit `abc1234`: 15 runs" in text
    # Complete only when each of the task's methods has its seeds: the override's runs fill no other method's.
    assert f"PandaReach-v3 (10 of {len(tasks.methods_of('PandaReach-v3')) * len(generalization.SEEDS)} runs)" in text
    # The pilot: each seed's test success per step and the median over seeds.
    assert (
        "## The KukaReachPrecise pilot (precise_pilot)" in text and "| 2,000 | 30 % | 50 % | 40 % (2 seeds) |" in text
    )
    assert (tmp_path / "img" / "generalization_PandaReach-v3.png").is_file()


def test_the_speed_screens_report_their_records(tmp_path: Path, monkeypatch) -> None:
    import page_kit
    import speed_pages

    folder = tmp_path / "screen"
    folder.mkdir()
    stored = {"command": "python benchmarks/ablation.py --name screen", "commit": "abc1234"}
    for seed, successes in enumerate([[0.5, 0.96, 1.0], [0.2, 0.5, 0.97]]):
        record = _record("ranked", seed, successes, **stored)
        records.save((folder / f"ranked_seed{seed}.json"), record)
    for name, value in (("RESULTS", tmp_path), ("IMG", tmp_path / "img")):
        monkeypatch.setattr(page_kit, name, value)
    monkeypatch.setattr(speed_pages, "SPEED_RUNS", ["screen"])
    (tmp_path / "img").mkdir()
    speed = "\n".join(speed_pages.speed_section())
    # 5 ms per step (train_s = steps / 200); both seeds reach 95 % (2,000 and 3,000 steps: median 2,500, 12 s); final
    # 100 % and 97 %.
    assert "| screen | `ranked` | [0, 1] | 5.0 | 2/2 | 2500 | 12 s | 98.5 % ± 1.5 % @ 3000 |" in speed
    assert "- `python benchmarks/ablation.py --name screen` at commit `abc1234`: 2 runs" in speed


def test_the_pages_reproduce_from_the_stored_records(tmp_path: Path, monkeypatch) -> None:
    """Every generated fragment of docs/ is what ``python -m benchmarks.pages`` makes of the records in
    benchmarks/results/ as committed: no figure on the pages is typed by hand or left behind by a study that moved
    on. The frozen diagnostics' sections are their stored fragments, with their figures."""
    import runpy

    import page_kit
    import robustness_page

    docs = BENCHMARKS.parent / "docs"
    monkeypatch.setattr(page_kit, "DOCS", tmp_path)
    monkeypatch.setattr(robustness_page, "DOCS", tmp_path / "elsewhere")  # the door passes its own folder
    monkeypatch.setattr(page_kit, "IMG", tmp_path / "img")
    door = runpy.run_path(str(BENCHMARKS / "pages" / "__main__.py"), run_name="door")["main"]
    with pytest.raises(SystemExit):
        door(["--pages", "elsewhere"])  # no options: refused before anything is written
    assert not (tmp_path / "generated").exists()
    door([])
    written = sorted((tmp_path / "generated").glob("*.md"))
    # No fragment left behind by a section that is gone: docs/generated/ holds what the door writes, no more.
    assert [f.name for f in written] == sorted(f.name for f in (docs / "generated").glob("*.md"))
    assert {"dependencies.md", "robustness.md", "tuning_answers.md", "speed_matched.md"} <= {f.name for f in written}
    for fragment in written:
        assert fragment.read_text() == (docs / "generated" / fragment.name).read_text(), fragment.name
    # The pages are hand-written around the fragments: each fragment is included by one, none is left out.
    included = set(re.findall(r'--8<-- "generated/([\w.]+)"', "".join(p.read_text() for p in docs.glob("*.md"))))
    assert {f.name for f in written} <= included
    for name in ("critic_probe", "step_cost", "tune_scaling"):
        assert (tmp_path / "img" / f"{name}.png").read_bytes() == (docs / "img" / f"{name}.png").read_bytes()
    assert (tmp_path / "img" / "distance_probe.png").is_file() and (
        tmp_path / "img" / "tuning_tpe_vs_random.png"
    ).is_file()


def test_a_record_is_dirty_for_uncommitted_code_not_for_what_studies_write(tmp_path: Path) -> None:
    import subprocess

    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "docs").mkdir()
    files = [tmp_path / "train.py", tmp_path / "benchmarks" / "results" / "run.json", tmp_path / "docs" / "page.md"]
    for path in files:
        path.write_text("0")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    for path in files[1:]:  # a study's record and a regenerated page: not the code that runs
        path.write_text("1")
    assert common.run_metadata(tmp_path)["dirty"] is False
    files[0].write_text("1")
    assert common.run_metadata(tmp_path)["dirty"] is True


def test_issue_23s_goals_are_judged_from_the_records_and_stay_open_until_ten_seeds() -> None:
    import her_pages

    def runs(task: str, curves: dict[str, list[list[float]]]) -> dict[str, list[dict]]:
        return {m: [_task_record(task, m, s, c) for s, c in enumerate(cs)] for m, cs in curves.items()}

    # Precise reach (threshold 90 %, a test every 1,000 steps): stock HER first at 4,000 steps, ranked HER at 2,000.
    precise = runs("KukaReachPrecise", {"ddpg_her": [[0, 0, 0, 0.9]] * 10, "ddpg_her_ranked": [[0, 0.95, 1, 1]] * 10})
    # Pushing: ranked HER twice stock HER's final success on 10 seeds, but only 4 seeds so far of the stock arm.
    push = runs("PandaPush-v3", {"ddpg_her": [[0.2], [0.3], [0.2], [0.3]], "ddpg_her_ranked": [[0.5], [0.6]] * 5})
    push["ddpg_her_ranked:fractions_of=transitions"] = push["ddpg_her"][:2]  # each ranked form: a line of its own
    reach = runs("FetchReach-v4", {"ddpg_her": [[1.0]] * 5, "ddpg_her_hybrid_tuned": [[0.99]] * 5})
    text = "\n".join(
        her_pages.goal_section({"KukaReachPrecise": precise, "PandaPush-v3": push, "FetchReach-v4": reach})
    )
    assert "2,000 against 4,000 (ratio 0.50×, goal ≤ 0.7×), P(fewer steps) 1.00" in text  # noqa: RUF001
    assert "(ratio 0.50×, goal ≤ 0.7×), P(fewer steps) 1.00, p = 0.000: **met**." in text  # noqa: RUF001
    assert "median final success 55.0 % against 25.0 % (2.20×, goal ≥ 1.5×)" in text  # noqa: RUF001
    assert "(`ddpg_her_ranked:fractions_of=transitions`) against stock DDPG + HER (2 and 4 seeds): median" in text
    assert "25.0 % against 25.0 % (1.00×" in text  # noqa: RUF001
    assert "open (4 of 10 seeds so far)" in text
    assert (
        "`ddpg_her_hybrid_tuned` -1.0 points (5 seeds); goal (within 2 points, ≥ 5 seeds) for its best form: **met**"
        in text
    )
    # Stock HER never at 90 % within the 4,000-step budget, ranked HER at 2,000: the ratio is bounded by the budget.
    never = runs("KukaReachPrecise", {"ddpg_her": [[0, 0, 0, 0.5]] * 10, "ddpg_her_ranked": [[0, 0.95, 1, 1]] * 10})
    text = "\n".join(her_pages.goal_section({"KukaReachPrecise": never}))
    assert "2,000 against never (half the seeds or more did not reach it) (ratio < 0.50×" in text  # noqa: RUF001
    assert "against the 4,000-step budget" in text
    assert text.rstrip().endswith("**met**.")
    # The standard reach tasks: ranked HER below stock HER on every seed (p < 0.05) is worse; one seed apart is not.
    worse = runs("PandaReach-v3", {"ddpg_her": [[1.0]] * 5, "ddpg_her_ranked": [[0.5]] * 5})
    same = runs("FetchReach-v4", {"td3_her": [[1.0]] * 5, "td3_her_ranked": [[1.0]] * 4 + [[0.5]]})
    lines = her_pages.goal_section({"PandaReach-v3": worse, "FetchReach-v4": same})
    assert lines[2].startswith("- PandaReach-v3, episode-ranked HER no worse than stock HER (p ≥ 0.05 or better): `dd")
    assert lines[2].endswith("P(improvement) 0.00, p = 0.004 (5 seeds): **not met**.")
    assert lines[3].endswith("`td3_her_ranked` against `td3_her` P(improvement) 0.40, p = 0.424 (5 seeds): **met**.")
    # Fewer than the issue's 5 seeds on either side: no verdict yet.
    partial = runs("KukaReachGoal-v0", {"ddpg_her": [[1.0]] * 5, "ddpg_her_ranked": [[1.0]] * 4})
    assert her_pages.goal_section({"KukaReachGoal-v0": partial})[2].endswith(": open (4 of 5 seeds so far).")
    # The buffer's default form is judged beside the studies' pinned one.
    default = runs("PandaReach-v3", {"ddpg_her": [[1.0]] * 5, "ddpg_her_ranked:fractions_of=transitions": [[0.5]] * 5})
    line = her_pages.goal_section({"PandaReach-v3": default})[2]
    assert "`ddpg_her_ranked:fractions_of=transitions` against `ddpg_her` P(improvement) 0.00" in line
    assert line.endswith("**not met**.")


def test_the_task_section_reports_how_often_an_episode_succeeds_at_once(tmp_path: Path) -> None:
    import generalization

    runs = [
        _task_record("PandaPush-v3", "ddpg_her_ranked", seed, [0.1, 0.2], episodes_trivial=[trivial, 100])
        for seed, trivial in enumerate((10, 30, 20))
    ]
    # Training episodes ended after 1,500 of the 2,000 steps: one in two succeeded on seed 0, none on 1, all on 2.
    for record, late in zip(runs, ([1.0, 0.0], [0.0, 0.0], [1.0, 1.0]), strict=True):
        record["episodes"] += [records.episode(1600 + i, 50, success, -50.0) for i, success in enumerate(late)]
    lines, _ = generalization.task_section("PandaPush-v3", {"ddpg_her_ranked": runs}, tmp_path / "curves.png")
    assert "| ddpg_her_ranked | 50 % |" in lines  # training episodes that succeeded in the budget's last quarter
    assert "first 2 steps, kept out of episode-ranked HER's priority set: 20.0 % (median over its 3 runs" in "\n".join(
        lines
    )
    assert "range 10.0-30.0 %" in "\n".join(lines)


def test_one_runner_builds_the_jobs_the_studies_own_commands_build(monkeypatch) -> None:
    import run

    import ablation
    import cross_task

    launched: list[tuple] = []
    monkeypatch.setattr(grid, "launch", lambda folder, jobs, *rest: launched.append((folder.name, jobs)))
    kuka = ["--methods", "ranked", "her:learning_rate=0.001", "--seeds", "3", "--timesteps", "2000"]
    run.main(["--study", "s", *kuka])
    monkeypatch.setattr(sys, "argv", ["ablation.py", "--name", "s", *kuka])
    ablation.main()
    push = ["--methods", "ddpg_her", "ddpg_her_ranked:priority_weight=0.25", "--seeds", "10"]
    run.main(["--task", "PandaPush-v3", "--study", "push", *push])
    monkeypatch.setattr(sys, "argv", ["cross_task.py", "--tasks", "PandaPush-v3", "--name", "push", *push])
    cross_task.main()
    (study, jobs), again, (task_study, task_jobs), task_again = launched
    assert (
        (study, jobs) == again
        and study == "s"
        and [j["name"] for j in jobs]
        == [
            "ranked_seed3",
            "her_learning_rate0.001_seed3",
        ]
    )
    assert jobs[1]["hyperparams"]["learning_rate"] == 0.001 and jobs[0]["config"]["timesteps"] == 2000
    assert (task_study, task_jobs) == task_again and task_study == "push"
    ranked = task_jobs[1]
    assert ranked["name"] == "PandaPush-v3/ddpg_her_ranked_priority_weight0.25_seed10"
    assert ranked["hyperparams"]["replay_buffer_kwargs"]["priority_weight"] == 0.25
    assert task_jobs[0]["name"] == "PandaPush-v3/ddpg_her_seed10"  # no overrides: the records' names as before
    run.main(["--task", "PandaPush-v3", "--methods", "ddpg_her"])  # the runner writes no page
    assert launched[-1][0] == "cross_task" and len(launched[-1][1]) == 5  # the study's folder and seeds by default


def test_every_stored_study_command_builds_its_jobs(monkeypatch) -> None:
    """Each `python benchmarks/run.py ...` of benchmarks/studies/*.sh, as bash expands it, names methods, tasks and
    settings the runner takes: a stored command cannot drift from the code it documents."""
    import run

    stub = 'python() { printf "%s\\0" "$@"; printf "\\n"; }'  # each call's arguments, NUL-separated, a line each
    calls = []
    for script in sorted((BENCHMARKS / "studies").glob("*.sh")):
        out = subprocess.run(
            ["bash", "-c", f'{stub}; source "$0"', str(script)], capture_output=True, text=True, check=True
        )
        calls += [line.split("\0")[:-1] for line in out.stdout.splitlines() if line]
    commands = [args[1:] for args in calls if args[0] == "benchmarks/run.py"]
    launched: list[list] = []
    monkeypatch.setattr(grid, "launch", lambda folder, jobs, *rest: launched.append(jobs))
    for argv in commands:
        run.main(argv)
    assert len(commands) > 40 and len(launched) == len(commands) and all(launched)
    methods = {job["method"] for jobs in launched for job in jobs}
    assert {"ddpg_her_per:priority_scope=episode", "td3_her_per:loss_adjusted=true"} <= methods


def test_a_grid_run_refuses_a_buffer_constant_its_buffer_does_not_take(tmp_path: Path) -> None:
    import jobs

    job = jobs.job("KukaReachGoal-v0", "ddpg_her:alpha=0.5", 0, smoke=True)  # PER's alpha; uniform HER trains
    with pytest.raises(ValueError, match=r"ddpg_her:alpha=0\.5: HerReplayBuffer takes no alpha"):
        grid.train_curve(job)
    job = jobs.job("KukaReachGoal-v0", "ddpg_her_per:priority_scope=episode", 0, smoke=True)
    job["config"] = {**job["config"], "timesteps": 200, "checkpoints": [200]}
    assert grid.train_curve(job)["buffer_kwargs"]["priority_scope"] == "episode"


def test_a_task_methods_overrides_reach_the_hyperparameters_the_buffer_and_the_budget() -> None:
    import jobs

    job = jobs.job("FetchReach-v4", "ddpg_her_safe:learning_rate=0.0005,n_sampled_goal=8,timesteps=3000", 0)
    assert job["hyperparams"]["learning_rate"] == 0.0005 and job["config"]["timesteps"] == 3000
    assert job["hyperparams"]["replay_buffer_kwargs"] == {
        "goal_selection_strategy": "future",
        "n_sampled_goal": 8,
        "terminate_on_success": True,
    }
    assert "timesteps" not in job["hyperparams"] and "n_sampled_goal" not in job["hyperparams"]


def test_the_studies_episode_ranked_her_methods_keep_counting_episodes_unless_told() -> None:
    import jobs

    def fractions(job: dict) -> str | None:
        return job["hyperparams"].get("replay_buffer_kwargs", {}).get("fractions_of")

    assert fractions(jobs.job("KukaReachPrecise", "td3_her_ranked", 10)) == "episodes"  # as its records ran
    assert fractions(jobs.job("PandaPush-v3", "ddpg_her_ranked:fractions_of=transitions", 10)) == "transitions"
    assert fractions(jobs.job("PandaPush-v3", "ddpg_her", 10)) is None  # the stock buffer takes no such key
    assert fractions(jobs.job("KukaReach-v0", "her_ranked", 0)) == "episodes"
    assert fractions(jobs.job("KukaReach-v0", "ranked", 0)) is None  # the transition-ranked buffer: not an HER method


def test_the_runner_refuses_an_unknown_method_naming_it(monkeypatch) -> None:
    import pytest
    import run

    monkeypatch.setattr(grid, "launch", lambda *args: pytest.fail("launched"))
    with pytest.raises(SystemExit, match="'ddpg_herr' is not one of"):
        run.main(["--task", "FetchReach-v4", "--methods", "ddpg_herr"])
    with pytest.raises(SystemExit, match="--smoke sets the budget and the tests; drop --timesteps"):
        run.main(["--task", "FetchReach-v4", "--methods", "ddpg_her", "--smoke", "--timesteps", "5000"])
    with pytest.raises(SystemExit, match=r"--methods: 'rankd:gamma=0\.9' is not one of"):
        run.main(["--methods", "rankd:gamma=0.9"])


def test_a_kuka_her_methods_buffer_overrides_join_the_yamls_string_kwargs() -> None:
    import jobs

    kwargs = jobs.job("KukaReach-v0", "her:n_sampled_goal=8", 0)["hyperparams"]["replay_buffer_kwargs"]
    assert kwargs == {"goal_selection_strategy": "future", "n_sampled_goal": 8}


def test_a_methods_reward_constants_reach_the_wrapper_or_are_refused_naming_them() -> None:
    import jobs
    import pytest

    job = jobs.job("FetchReach-v4", "ddpg_her_hybrid_tuned_safe:sparse_reward=0.5", 0)
    assert job["reward_kwargs"]["sparse_reward"] == 0.5 and job["reward_kwargs"]["preset"] == "kuka-tuned"
    assert "sparse_reward" not in job["hyperparams"]
    # The env's keys are the package's envs' (end_on_success is the Kuka task's); elsewhere the hybrid reward's.
    fetch = jobs.job("FetchReach-v4", "ddpg_her_hybrid_tuned_safe:end_on_success=true", 0)
    assert fetch["reward_kwargs"]["end_on_success"] is True and "end_on_success" not in fetch["env_kwargs"]
    kuka = jobs.job("KukaReach-v0", "potential:end_on_success=false", 0)
    assert kuka["env_kwargs"]["end_on_success"] is False and "end_on_success" not in kuka["reward_kwargs"]
    assert jobs.job("KukaReach-v0", "hybrid:zone1_reward=2", 0)["reward_kwargs"] == {"zone1_reward": 2}
    with pytest.raises(
        SystemExit, match="'ddpg_her:sparse_reward=1' trains on the env's own reward, which takes no sparse_reward"
    ):
        jobs.job("FetchReach-v4", "ddpg_her:sparse_reward=1", 0)
    with pytest.raises(SystemExit, match="takes no zone1_reward"):
        jobs.job("KukaReach-v0", "original:zone1_reward=1", 0)


def test_the_priority_lines_read_the_share_each_test_recorded() -> None:
    import generalization

    record = _task_record("PandaPush-v3", "ddpg_her_ranked", 0, [0.2, 0.5], buffer_class="EpisodeRankedHerReplayBuffer")
    record["buffer_kwargs"] = {}
    for point, share in zip(record["curve"], (0.1, 0.3), strict=True):  # what the run's buffer reported at each test
        point["priority_share"] = share
    # 15 training episodes ended in the budget's last quarter (after 1,500 of 2,000 steps), 7 of them successful.
    record["episodes"] = [records.episode(1600 + i, 50, float(i < 7), -50.0) for i in range(15)]
    assert generalization.priority_shares(record) == [0.1, 0.3]
    lines = "\n".join(generalization.priority_lines({"ddpg_her_ranked": [record]}))
    assert "held 30.0 % of the sampled transitions" in lines and "replayed 1.7× as often" in lines  # noqa: RUF001
    assert "| final success_rate | priority share at 1,000 steps | at the end |" in lines
    assert "| 50 % | 10.0 % | 30.0 % | 47 % |" in lines


def test_every_stored_episode_ranked_her_record_carries_its_priority_share_at_every_test() -> None:
    """The records are one schema: a page never rebuilds what a run's buffer did (31 runs from before the buffer
    reported it were given theirs once, from their own training episodes, and say so)."""
    import generalization

    found = 0
    for path in sorted(common.RESULTS.rglob("*_seed*.json")):
        record = json.loads(path.read_text())
        if "runs" in path.parts or not record.get("finished"):
            continue
        if record.get("buffer_class") == "EpisodeRankedHerReplayBuffer":
            found += 1
            assert all("priority_share" in point for point in record["curve"]), path
            assert generalization.priority_shares(record) == [p["priority_share"] for p in record["curve"]]
    assert found >= 139
    rebuilt = [p for p in common.RESULTS.rglob("*_seed*.json") if "priority_share_rebuilt" in json.loads(p.read_text())]
    assert len(rebuilt) == 31


def _robustness_record(method: str, seed: int, held: float) -> dict:
    """A grid record whose every cell holds 10 episodes: all reached, ``held`` of them stayed within 1 cm."""
    import robustness

    n_held = round(10 * held)
    cell = {
        "final_error": [0.004] * 10,
        "hold_distance": [0.01] * n_held + [0.08] * (10 - n_held),
        "reached": [True] * 10,
    }
    return {"method": method, "seed": seed, "episodes": 10, "cells": {c: cell for c in robustness.CELLS},
            "command": "python benchmarks/robustness.py evaluate", "commit": "abc1234"}  # fmt: skip


def test_the_robustness_page_judges_each_cell_against_the_original(tmp_path: Path, monkeypatch) -> None:
    import robustness_page

    grid_folder = tmp_path / "results" / "study_grid"
    grid_folder.mkdir(parents=True)
    for seed in range(5):
        for method, held in (("original", 0.0), ("ranked", 1.0), ("hybrid", 0.0 if seed % 2 else 0.1)):
            records.save_evaluation(grid_folder / f"{method}_seed{seed}.json", _robustness_record(method, seed, held))
    monkeypatch.setattr(robustness_page, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(robustness_page, "DOCS", tmp_path / "docs")
    (tmp_path / "docs" / "generated").mkdir(parents=True)
    (tmp_path / "docs" / "img").mkdir()
    page = robustness_page.write("study").read_text()
    # The ranked arm held every episode (p < 0.05); the hybrid arm's 10 % on 3 of 5 seeds is no clear difference.
    assert "| nominal | 100 % / 0 % | 100 % / 100 % (held: helped) | 100 % / 7 % |" in page
    assert "| realistic | 100 % / 0 % | 100 % / 100 % (held: helped) | 100 % / 7 % |" in page
    # Held within 2 cm: every seed's hold distance of 1 cm counts, at 5 cm too; the final error in mm.
    full = "100 % [100 %, 100 %]"
    assert f"| nominal | 5 | {full} | 4 [4, 4] | {full} | {full} | 0.50, 1.00 |" in page  # success tied, hold not
    assert (tmp_path / "docs" / "img" / "robustness.png").is_file()


def test_the_hold_goal_pools_every_test_episode_of_every_seed() -> None:
    import robustness_page

    records = [_robustness_record(robustness_page.HOLD_METHOD, seed, held) for seed, held in enumerate([1.0, 0.9])]
    lines = "\n".join(robustness_page.goal_lines(records))
    # 19 of 20 episodes held within 2 cm (95 %: met), a median error of 4 mm (met), every episode reached (met).
    assert "| held 1 s within 2 cm, realistic | 95 % | [76 %, 99 %] | ≥ 95 % | yes |" in lines
    assert "| median final error (mm), realistic | 4.0 | — | ≤ 10.0 | yes |" in lines
    records[1]["cells"]["nominal"] = {**records[1]["cells"]["nominal"], "reached": [False] + [True] * 9}
    assert "| success, nominal | 95 % | [76 %, 99 %] | ≥ 99 % | no |" in "\n".join(robustness_page.goal_lines(records))
    assert "Not measured yet" in robustness_page.goal_lines(records, "another")[0]


def test_the_arm_pages_reproduce_from_their_records(tmp_path: Path, monkeypatch) -> None:
    """docs/generated/robustness.md and actor_latency.md are what robustness_page makes of the committed records."""
    import robustness_page

    docs = BENCHMARKS.parent / "docs"
    monkeypatch.setattr(robustness_page, "DOCS", tmp_path)
    (tmp_path / "generated").mkdir()
    (tmp_path / "img").mkdir()
    robustness_page.write()
    for name in ("robustness.md", "actor_latency.md"):
        assert (tmp_path / "generated" / name).read_text() == (docs / "generated" / name).read_text(), name


def test_a_figure_labels_a_method_with_its_long_numbers_shortened() -> None:
    import page_kit
    import speed_pages

    assert page_kit.label(speed_pages.TUNED_GAMMA) == (
        "ranked:gamma=0.92,priority_weight=0.713,priority_fraction=0.302,drop_fraction=0.00628"
    )
    assert page_kit.label("her:learning_rate=0.001,train_freq=2") == "her:learning_rate=0.001,train_freq=2"


def test_an_invocation_keeps_what_earlier_ones_recorded_in_the_folders_meta(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(grid, "run_grid", lambda *args, **kwargs: 0)
    grid.launch(tmp_path, [], {}, {"tasks": {"PandaPush-v3": {"timesteps": 100}}}, None, 1)
    grid.launch(tmp_path, [], {"config": {"timesteps": 25}}, {"methods": ["her"]}, None, 1)
    grid.launch(tmp_path, [], {"config": {"timesteps": 50}}, {"methods": ["her", "ranked"]}, None, 1)
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["tasks"] == {"PandaPush-v3": {"timesteps": 100}}  # a task study's, kept by the KukaReach-v0 studies
    assert meta["methods"] == ["her", "ranked"] and meta["config"] == {"timesteps": 50}  # added to; the latest's


def test_the_replay_page_says_which_replay_helped_on_which_measure(tmp_path: Path, monkeypatch) -> None:
    import page_kit
    import replay_pages

    folder = tmp_path / "replay"
    folder.mkdir()
    curves = {  # ranked: at 95 % a test earlier on every seed; per: no faster, lower at the end on every seed
        "original": [[0.2, 0.5, 0.96, 1.0]] * 5,
        "ranked": [[0.3, 0.96, 1.0, 1.0]] * 5,
        "ddpg_per": [[0.2, 0.5, 0.96, 0.6]] * 5,
    }
    for method, runs in curves.items():
        for seed, successes in enumerate(runs):
            record = _record(method, seed, successes, env_id="KukaReach-v0", task="KukaReach-v0", **RUN_BY)
            records.save(folder / f"{method}_seed{seed}.json", record)
    monkeypatch.setattr(page_kit, "RESULTS", tmp_path)
    monkeypatch.setattr(page_kit, "IMG", tmp_path)
    answers: list = []
    text = "\n".join(replay_pages.replay_section(answers))
    assert "| KukaReach-v0 | `ranked` | 5 | 5/5 | 2,000 |" in text
    # The uniform replay's seconds; ranked's time over them.
    assert "| 20 s | — | — |" in text and "| 1.00× (5) | 1.00, p = 0.004 |" in text  # noqa: RUF001
    (question, answer, heading) = answers[0]
    assert question == "Which replay beats SB3's uniform replay, and where?"
    assert (
        answer
        == "`ddpg_per` on KukaReach-v0: hurt (final success); `ranked` on KukaReach-v0: helped (env steps to 95 %)"
    )
    assert heading == "Which replay, when (replay)" and (tmp_path / "replay.png").is_file()
    # The users' table: a row per replay, a column per task and its uniform replay, and the row's reading.
    parts = text.split("## Which replay, for your task (replay_parts)")[1]
    assert "| replay | KukaReach-v0 (`original`) | reading |" in parts
    reading = "use it on tasks like KukaReach-v0 (`original`)"
    assert f"| the paper's reward ranking | helped (env steps to 95 %) | {reading} |" in parts
    assert "| PER | hurt (final success) | leave it out: it only hurt where it made a difference |" in parts
    # PER's last test as uniform replay's: nothing to say of it but that it made no clear difference.
    for seed in range(5):
        record = _record("ddpg_per", seed, [0.2, 0.5, 0.96, 1.0], env_id="KukaReach-v0", task="KukaReach-v0", **RUN_BY)
        records.save(folder / f"ddpg_per_seed{seed}.json", record)
    answers = []
    replay_pages.replay_section(answers)
    assert answers[0][1] == (
        "`ranked` on KukaReach-v0: helped (env steps to 95 %); no clear difference in the other 1 of 2 comparisons"
    )


RUN_BY = {"command": "python benchmarks/run.py --study replay", "commit": "abc1234"}


def test_a_replays_training_time_is_over_the_uniform_replays_of_the_same_seed_and_invocation() -> None:
    import replay_pages

    def run(seed: int, seconds: float, commit: str = "abc1234") -> dict:
        return {"seed": seed, "curve": [{"train_s": seconds}], **RUN_BY, "commit": commit}

    uniform = [run(0, 100.0), run(1, 200.0), run(2, 50.0, commit="def5678")]
    assert replay_pages.time_cell(uniform, uniform, is_uniform=True) == "100 s"  # the median seconds
    # Seeds 0 and 1 ran with their uniform runs (ratios 1.5 and 1.2); seed 2 by another invocation: not paired.
    per = [run(0, 150.0), run(1, 240.0), run(2, 60.0)]
    assert replay_pages.time_cell(per, uniform, is_uniform=False) == "1.35× (2)"  # noqa: RUF001
    assert replay_pages.time_cell([run(3, 10.0)], uniform, is_uniform=False) == "—"


def test_each_replay_is_compared_with_its_own_algorithms_uniform_replay(tmp_path: Path, monkeypatch) -> None:
    """On a task with DDPG and TD3 rows, TD3's PER is judged against TD3 with uniform replay, not against DDPG's."""
    import page_kit
    import replay_pages

    folder = tmp_path / "replay" / "PandaPush-v3"
    folder.mkdir(parents=True)
    finals = {("ddpg_her", "ddpg"): 0.1, ("td3_her", "td3"): 0.5, ("td3_her_per", "td3"): 0.5}
    finals |= {("ddpg_her_ranked", "ddpg"): 0.1}
    for (method, algo), final in finals.items():
        for seed in range(5):
            task = {"env_id": "PandaPush-v3", "task": "PandaPush-v3"}
            record = _record(method, seed, [0.0, final / 2, final], algo=algo, **task, **RUN_BY)
            records.save(folder / f"{method}_seed{seed}.json", record)
    monkeypatch.setattr(page_kit, "RESULTS", tmp_path)
    monkeypatch.setattr(page_kit, "IMG", tmp_path)
    answers: list = []
    lines = replay_pages.replay_section(answers)
    rows = [line for line in lines if line.startswith("| PandaPush-v3 |")]
    methods = ["`ddpg_her`", "`ddpg_her_ranked`", "`td3_her`", "`td3_her_per`"]  # each base first
    assert [row.split(" | ")[1] for row in rows] == methods
    assert rows[2].endswith("| — | — |") and "| 0.50, p = 1 |" in rows[3]  # td3_her is a baseline itself
    assert answers[0][1] == "no clear difference in any of the 2 comparisons"
    # The users' table: each replay's column is its own algorithm's uniform replay; elsewhere it did not run.
    assert "| replay | PandaPush-v3 (`ddpg_her`) | PandaPush-v3 (`td3_her`) | reading |" in lines
    assert "| PER | not run | ≈ | no task here gives a measured reason to add it |" in lines
    assert "| the paper's reward ranking | ≈ | not run | no task here gives a measured reason to add it |" in lines


def test_an_answer_names_what_helped_or_hurt_and_counts_the_rest() -> None:
    import page_kit

    assert (
        page_kit.findings([None, "`a` on T: helped", None])
        == "`a` on T: helped; no clear difference in the other 2 of 3 comparisons"
    )
    assert page_kit.findings(["`a` on T: helped"]) == "`a` on T: helped"
    assert page_kit.findings([None] * 4) == "no clear difference in any of the 4 comparisons"


def test_the_sbx_page_judges_each_sbx_method_against_its_sb3_twin(tmp_path: Path, monkeypatch) -> None:
    import page_kit
    import speed_pages

    folder = tmp_path / "sbx" / "PandaReach-v3"
    folder.mkdir(parents=True)
    finals = {"td3_her": [0.5, 0.6, 0.5, 0.6, 0.5], "td3_her:backend=sbx": [1.0] * 5}  # SBX above SB3 on every seed
    finals |= {"td3_her_ranked": [1.0] * 5, "td3_her_ranked:backend=sbx": [1.0] * 5}
    for method, values in finals.items():
        for seed, value in enumerate(values):
            record = _task_record("PandaReach-v3", method, seed, [0.0, 0.5 * value, value])
            record["curve"][-1]["train_s"] = 10.0 if "sbx" in method else 20.0
            records.save(folder / f"{method.replace(':', '_').replace('=', '')}_seed{seed}.json", record)
    monkeypatch.setattr(page_kit, "RESULTS", tmp_path)
    answers: list = []
    text = "\n".join(speed_pages.sbx_section(answers))
    row = next(line for line in text.splitlines() if "`td3_her:backend=sbx` against `td3_her`" in line)
    assert row.endswith("| 1.00 (p = 0.01) | helped | 0.50\u00d7 |")
    row = next(line for line in text.splitlines() if "`td3_her_ranked:backend=sbx` against `td3_her_ranked`" in line)
    assert row.endswith("| no clear difference | 0.50\u00d7 |")
    assert (
        answers[0][1]
        == "`td3_her:backend=sbx` on PandaReach-v3: helped; no clear difference in the other 1 of 2 comparisons"
    )


def test_the_arms_page_meets_its_goal_only_with_every_one_of_ten_seeds_at_95_percent(tmp_path, monkeypatch) -> None:
    import page_kit
    import replay_pages

    folder = tmp_path / "arms"
    folder.mkdir()
    curves = {  # xarm6: every seed reaches 95 %; franka_panda: one of the ten does not
        "ranked:robot=xarm6": [[0.3, 0.96, 1.0]] * 10,
        "ranked:robot=franka_panda": [[0.3, 0.96, 1.0]] * 9 + [[0.1, 0.5, 0.9]],
        "her:robot=xarm6": [[0.96, 1.0, 1.0]] * 3,
    }
    for method, runs in curves.items():
        for seed, successes in enumerate(runs):
            records.save(
                folder / f"{method.replace(':', '_').replace('=', '')}_seed{seed}.json",
                _record(method, seed, successes),
            )
    monkeypatch.setattr(page_kit, "RESULTS", tmp_path)
    monkeypatch.setattr(page_kit, "IMG", tmp_path)
    answers: list = []
    text = "\n".join(replay_pages.arms_section(answers))
    assert "| xarm6 | `ranked` | 10 | 10/10 | 2,000 | 2,000 [2,000, 2,000] | 100.0 % [100.0 %, 100.0 %] |" in text
    assert "| franka_panda | `ranked` | 10 | 9/10 | 2,000 | — |" in text  # no IQM of steps unless every seed got there
    assert "| xarm6 | `her` | 3 | 3/3 | 1,000 |" in text
    assert answers[0][1] == (
        "franka_panda: not met (9 of 10 seeds within 3,000, IQM — env steps); "
        "xarm6: met (10 of 10 seeds within 3,000, IQM 2,000 [2,000, 2,000] env steps)"
    )
    assert (tmp_path / "arms.png").is_file()


def test_the_per_cost_answer_is_met_only_when_every_size_at_a_million_is_within_the_target(tmp_path, monkeypatch):
    import per_throughput

    def row(size: float, per: float) -> dict:
        return {"size": size, "n_envs": 1, "stock_step_us": 100.0, "per_step_us": 100 * per, "per_ratio": per,
                "per_ratio_range": [per, per], "ranked_ratio": 1.0, "ranked_ratio_range": [1.0, 1.0]}  # fmt: skip

    data = {"steps": 100, "repeats": 1, "commit": "abc1234", "batch_size": 256, "target": 1.5}
    monkeypatch.setattr(per_throughput, "RESULTS", tmp_path)
    for ratios, said in (((1.2, 1.4), "yes: 1.40\u20131.40\u00d7"), ((1.2, 1.4, 1.6), "no: 1.40\u20131.60\u00d7")):
        rows = [row(1e5, ratios[0]), *(row(1e6, r) for r in ratios[1:])]
        (tmp_path / "per_throughput.json").write_text(json.dumps({**data, "results": rows}))
        answers: list = []
        text = "\n".join(per_throughput.per_section(answers))
        assert "| 1e+06 | 1 | 100 | 140 |" in text
        assert answers[0][1] == f"{said} (medians)"  # the size below a million does not count


def test_the_step_profile_answers_with_the_fastest_config_and_the_floor_against_the_first(tmp_path, monkeypatch):
    import step_profile

    def row(env: float, gradient: float, floor: float) -> dict:
        parts = {"env": env, "act": 0.5, "add": 0.1, "sample": 0.4, "gradient": gradient, "loop": 0.0}
        return {**parts, "total": sum(parts.values()), "gradient_floor": floor}

    data = {
        "env_id": "PandaPush-v3", "configs": ["td3/sb3/her", "td3/sbx/her"], "command": "step_profile.py",
        "commit": "abc1234", "dirty": False, "machine": {"cpus": 2}, "load_average": [1.0, 2.0], "repeats": 3,
        "steps": 100, "matmul_gflops": [50.0],
        # first: 10 ms a step (gradient 8); SBX: 5 ms (gradient 3); the floors of the gradient step: 1 and 2 ms.
        "median_ms": {"td3/sb3/her": row(1.0, 8.0, 1.0), "td3/sbx/her": row(1.0, 3.0, 2.0)},
    }  # fmt: skip
    (tmp_path / "step_profile.json").write_text(json.dumps(data))
    monkeypatch.setattr(step_profile, "RESULTS", tmp_path)
    answers: list = []
    text = "\n".join(step_profile.step_profile_section(answers))
    assert "| `td3/sbx/her` | 1.00 | 0.50 | 0.10 | 0.40 | 3.00 | 0.00 | 5.00 | 200 | 0.50 | 2.00 |" in text
    # The floor: env + act + the smallest gradient floor, (1 + 0.5 + 1) / 10.
    assert (
        answers[0][1]
        == "`td3/sbx/her`: 0.50\u00d7 `td3/sb3/her`; the matrix products alone bound it at \u2265 0.25\u00d7"
    )


def test_the_her_buffer_cost_answer_is_judged_by_the_median_ratio(tmp_path, monkeypatch) -> None:
    import her_throughput

    monkeypatch.setattr(her_throughput, "RESULTS", tmp_path)
    data = {"size": 1_000_000, "blocks": 4, "block": 100, "repeats": 3, "commit": "abc1234", "dirty": False}
    for ratio, said in ((0.46, "yes"), (0.51, "no")):
        times = {"stock": [1.0, 1.0], "ranked": [ratio, ratio]}
        (tmp_path / "her_throughput.json").write_text(
            json.dumps({**data, "ms_per_step": times, "ratio_median": ratio, "ratio_range": [ratio - 0.01, ratio]})
        )
        answers: list = []
        text = "\n".join(her_throughput.her_throughput_section(answers))
        assert f"EpisodeRankedHerReplayBuffer {ratio:.2f} ms per step" in text
        assert answers[0][1] == f"{said}: {ratio:.2f}\u00d7 ({ratio - 0.01:.2f}\u2013{ratio:.2f})"
        assert len(answers) == 1 and "Prioritized" not in text  # measured before PER was beside
    # With the prioritized HER buffer beside: its own answer, against issue #40's bar.
    for ratio, said in ((0.4, "yes"), (1.6, "no")):
        times = {"stock": [1.0, 1.0], "ranked": [0.5, 0.5], "per": [ratio, ratio]}
        record = {**data, "ms_per_step": times, "ratio_median": 0.5, "ratio_range": [0.5, 0.5]}
        record |= {"per_ratio_median": ratio, "per_ratio_range": [ratio, ratio + 0.1]}
        (tmp_path / "her_throughput.json").write_text(json.dumps(record))
        answers = []
        text = "\n".join(her_throughput.her_throughput_section(answers))
        assert f"priority update of the batch {ratio:.2f} ms, {ratio:.2f}\u00d7 SB3's add + sample" in text
        assert answers[1][0].startswith("Does prioritized HER's add + sample + priority update cost \u2264 1.5\u00d7")
        assert answers[1][1] == f"{said}: {ratio:.2f}\u00d7 ({ratio:.2f}\u2013{ratio + 0.1:.2f})"


def test_the_measure_door_names_its_measurements_and_runs_one() -> None:
    import subprocess

    door = [sys.executable, "-m", "benchmarks.measure"]
    root = BENCHMARKS.parent
    refused = subprocess.run([*door, "no_such"], cwd=root, capture_output=True, text=True)
    assert refused.returncode == 1 and "NAME one of: actor_latency, buffer_throughput" in refused.stderr
    shown = subprocess.run([*door, "env_throughput", "--help"], cwd=root, capture_output=True, text=True)
    assert shown.returncode == 0 and shown.stdout.startswith("usage: benchmarks.measure env_throughput [-h]")


def test_the_tuning_study_answers_are_read_from_its_sections() -> None:
    import tune_study_page

    def held(mean: float, goal_met: bool = False) -> dict:
        return {"label": f"m{mean}", "mean": mean, "goal_met": goal_met}

    studies = {"tpe_vs_random": {"probability_of_improvement": 0.2, "p": 0.01}}
    # The dense reading's order holds (0.1 < 0.2 < 0.3 < 0.4), the sparse one's does not.
    heldout = {"original": held(0.1), "hybrid": held(0.2), "ranked": held(0.3), "paper": held(0.4, goal_met=True)}
    heldout |= {"original:reward_type=sparse": held(0.5), "ranked:reward_type=sparse": held(0.6), "t": held(1, True)}
    rows = tune_study_page.answers(studies, heldout)[2:-1]
    assert "| no: random search did better (P = 0.20, p = 0.010) |" in rows[0]
    assert "| yes: m0.4, m1 |" in rows[1] and "| for dense -d only |" in rows[2]
    assert len(tune_study_page.answers({}, {})) == 3  # the header alone: nothing run


def test_the_train_speed_section_lists_each_stored_comparison(tmp_path: Path, monkeypatch) -> None:
    import train_speed

    monkeypatch.setattr(train_speed, "RESULTS", tmp_path)
    assert train_speed.train_speed_section([]) == []  # nothing measured: no section
    seconds = {"this": [10.0, 12.0, 11.0], "reference": [10.0, 10.0, 10.0]}
    for against, dirty in (("aaa1111", False), ("bbb2222", True)):
        record = {"commit": "ccc3333", "dirty": dirty, "against": against, "seconds": seconds}
        record |= {"ratios": [1.0, 1.2, 1.1]}
        record |= {"command": f"python -m benchmarks.measure train_speed --against {against}", "ratio_median": 1.1}
        (tmp_path / f"train_speed_against_{against}.json").write_text(json.dumps(record))
    answers: list = []
    text = "\n".join(train_speed.train_speed_section(answers))
    assert "| `ccc3333` against `aaa1111` | `python -m benchmarks.measure train_speed --against aaa1111` |" in text
    assert "| 11.0 / 10.0 | 1.100x (1.00 / 1.20 / 1.10) |" in text
    assert "| `ccc3333` with uncommitted edits against `bbb2222` |" in text
    assert answers == [
        (
            "Is `make train` slower than before a change?",
            "`ccc3333` / `aaa1111`: 1.100x; `ccc3333` / `bbb2222`: 1.100x",
            "make train's wall time (train_speed)",
        )
    ]


def test_the_pages_one_iqm_cell_is_the_scipy_iqm_and_its_bootstrap_interval_in_one_percent_format() -> None:
    from scipy import stats

    values = [0.2, 0.4, 0.6, 0.8, 1.0, 0.9]
    iqm, low, high = common.iqm_ci(values)
    assert iqm == pytest.approx(stats.trim_mean(values, 0.25)) and low < iqm < high
    assert common.iqm_cell(values, 1) == f"{100 * iqm:.1f} % [{100 * low:.1f} %, {100 * high:.1f} %]"
    assert common.iqm_cell([0.5, 0.5]) == "50 % [50 %, 50 %]"  # every seed alike: no interval to resample
    assert common.iqm_cell([1200.0, 3400.0], show=common.count).startswith("2,300 [")


def test_the_moonshot_is_decided_only_at_its_seeds_and_by_all_three_of_its_bars() -> None:
    import replay_pages

    base_of = {"ddpg_her": "ddpg_her", "ddpg_her_per": "ddpg_her", "td3_her": "td3_her", "td3_her_per": "td3_her"}
    uniform, better = [0.30 + 0.01 * i for i in range(10)], [0.45 + 0.01 * i for i in range(10)]
    finals = {"ddpg_her": uniform, "ddpg_her_per": better, "td3_her": uniform, "td3_her_per": uniform}
    said, sentence = replay_pages.moonshot(finals, base_of)
    assert said == "met" and sentence.startswith("`ddpg_her_per` (the highest of 2 replays' ratios) against `ddpg_her`")
    assert "median final success 1.43× [" in sentence  # noqa: RUF001
    assert "P(improvement) 1.00" in sentence and "10 and 10 seeds" in sentence
    # The ratio's interval: around the ratio, and narrower for less spread seeds.
    low, high = replay_pages.ratio_ci(better, uniform)
    assert low < 0.495 / 0.345 < high and high - low < 1
    tight = replay_pages.ratio_ci([0.495 + 0.001 * i for i in range(10)], [0.345 + 0.001 * i for i in range(10)])
    assert tight[0] > low and tight[1] < high
    assert replay_pages.ratio_ci([0.4] * 5, [0.2] * 5) == (2.0, 2.0)
    assert replay_pages.moonshot({**finals, "ddpg_her_per": better[:9]}, base_of)[0] == "not decided"
    close = [0.36 + 0.01 * i for i in range(10)]  # 1.17x: P and p pass, the ratio does not
    assert replay_pages.moonshot({**finals, "ddpg_her_per": close}, base_of)[0] == "not met"
    assert replay_pages.moonshot({"ddpg_her": uniform}, base_of)[0] == "not decided"
