"""docs/benchmarks.md's fragments (docs/generated/) from the saved results, for ``python -m benchmarks.pages``.

The question -> answer table (``benchmarks_answers.md``), then each section's body: the training studies' from
``speed_pages``, ``ablation_pages`` and ``replay_pages`` (what they read from the records in ``page_kit``), each
measurement's from beside its script in ``benchmarks/measure/``, the frozen diagnostics' as stored
(``page_kit.frozen``).
"""

from __future__ import annotations

import re
from itertools import pairwise
from pathlib import Path

import page_kit
from ablation_pages import ablation_section, terms_section
from buffer_throughput import buffer_section
from env_throughput import env_section
from her_priorities import priorities_section
from her_throughput import her_throughput_section
from page_kit import anchor, copy_figures, frozen
from per_throughput import per_section
from replay_pages import arms_section, replay_section
from speed_pages import matched_section, sbx_section, speed_section
from step_profile import step_profile_section
from train_speed import train_speed_section

from common import Summary, table_head


def write() -> None:
    page_kit.IMG.mkdir(parents=True, exist_ok=True)
    answers: Summary = []
    sections = [
        *env_section(answers),
        *buffer_section(answers),
        *her_throughput_section(answers),
        *per_section(answers),
        *priorities_section(answers),
        *frozen("tune_scaling"),
        *ablation_section(answers, "ablation"),
        *ablation_section(answers, "ablation_50k"),
        *ablation_section(answers, "buffer_sweep"),
        *ablation_section(answers, "buffer_fractions"),
        *ablation_section(answers, "lr_sweep"),
        *ablation_section(answers, "terms"),
        *terms_section(),
        *terms_section("terms5_td3"),
        *frozen("critic_probe"),
        *frozen("critic_probe_fetch"),
        *frozen("critic_probe_fetch_saturation"),
        *frozen("step_cost"),
        *frozen("step_cost_levers"),
        *step_profile_section(answers),
        *sbx_section(answers),
        *speed_section(),
        *matched_section(answers),
        *ablation_section(answers, "speed_final"),
        *arms_section(answers),
        *replay_section(answers),
        *train_speed_section(answers),
    ]
    copy_figures(sections, page_kit.IMG)
    folder = write_fragments(sections)
    table = table_head("| question | answer, as measured | section |")
    table += [f"| {question} | {answer} | [{heading}]({anchor(heading)}) |" for question, answer, heading in answers]
    (folder / "benchmarks_answers.md").write_text("\n".join(table) + "\n")
    print(f"wrote docs/benchmarks.md's fragments in {folder}")


def fragment_name(heading: str) -> str:
    """A section's fragment: ``## <title> (<study>)`` is ``<study>.md``, another ``## <title>`` its anchor's name."""
    study = re.search(r"\((\w+)\)$", heading)
    return study.group(1) if study else anchor(heading[3:]).removeprefix("#").replace("-", "_")


def write_fragments(sections: list[str]) -> Path:
    """Each ``## <title>`` section's body as ``docs/generated/<name>.md`` (:func:`fragment_name`; pymdownx.snippets):
    the hand-written docs/benchmarks.md, and any page that quotes a section, include it under their own heading."""
    folder = page_kit.DOCS / "generated"
    folder.mkdir(exist_ok=True)
    starts = [i for i, line in enumerate(sections) if line.startswith("## ")] + [len(sections)]
    for start, end in pairwise(starts):
        body = "\n".join(sections[start + 1 : end]).strip()
        (folder / f"{fragment_name(sections[start])}.md").write_text(body + "\n")
    return folder
