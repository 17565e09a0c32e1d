"""Every generated fragment of docs/ and its figures, from the stored records: ``python -m benchmarks.pages``

The pages wing's one door: no study or measurement writes a page. The pages are hand-written around the fragments
they include (``docs/generated/*.md``): docs/benchmarks.md's sections (``benchmarks_page``: the training studies'
and, from beside each script in ``benchmarks/measure/``, the measurements'), docs/generalization.md's
(``generalization``), the robustness and actor-latency fragments (``robustness_page``), docs/tuning_study.md's from
its Optuna storage (``tune_study_page``) and the dependency count's. Nothing in them is typed by hand: every number
comes from ``benchmarks/results/``.
"""

import argparse
import sys
from pathlib import Path

WINGS = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(WINGS / "pages"), str(WINGS / "measure"), str(WINGS)]  # the wings import each other by name


def main(argv: list[str] | None = None) -> None:
    # No options: --help prints what it writes, anything else is refused by name.
    parser = argparse.ArgumentParser("python -m benchmarks.pages", description=__doc__)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.parse_args(argv)
    import benchmarks_page
    import page_kit
    import robustness_page
    import tune_study_page
    from dependency_count import dependency_section

    import generalization

    benchmarks_page.write()
    print(f"wrote generalization's fragments in {generalization.write(page_kit.RESULTS / 'cross_task', page_kit.DOCS)}")
    print(f"wrote {robustness_page.write(docs=page_kit.DOCS)}")
    print(f"wrote the tuning study's fragments in {tune_study_page.write(docs=page_kit.DOCS)}")
    fragment = page_kit.DOCS / "generated" / "dependencies.md"
    fragment.write_text("\n".join(dependency_section()))
    print(f"wrote {fragment}")


if __name__ == "__main__":
    main()
