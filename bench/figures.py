"""Re-draw the figures of docs/results.md from the results files in the repository (no flight,
no training): the held-out SR / CVR chart, the anytime curve and the shipped priors' training
curves. Each figure's numbers come from the file named beside it.

    python bench/figures.py [--out docs/results]

    heldout-generalize-table.png   docs/results/heldout-generalize.json (per-layout rates)
    anytime.png                    docs/results/anytime.json (per-layout rates at each budget),
                                   and anytime-paper.json (the paper's policy) below it
    train-curve-<method>.png       the 'curve' in each shipped prior's metadata
                                   (ros_ws/src/micrl_planner/micrl_planner/data/<method>.pt)
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
RESULTS = HERE.parent / 'docs' / 'results'


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--out', default=str(RESULTS), help='folder for the PNGs')
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    from micrl_planner.evaluation.config import label
    from micrl_planner.evaluation.report import save_table
    from micrl_planner.learning.methods import load_default_prior, names
    from micrl_planner.training.train import save_curve

    save_table(json.loads((RESULTS / 'heldout-generalize.json').read_text()),
               out / 'heldout-generalize-table.png')
    print(out / 'heldout-generalize-table.png')

    sys.path.insert(0, str(HERE))
    import anytime

    paper = RESULTS / 'anytime-paper.json'
    anytime.plot(json.loads((RESULTS / 'anytime.json').read_text()), out / 'anytime.png',
                 json.loads(paper.read_text()) if paper.exists() else None)
    print(out / 'anytime.png')

    for method in names(uses_prior=True):
        prior = load_default_prior(method)
        curve = prior.metadata.get('curve') if prior is not None else None
        if curve:
            path = out / f'train-curve-{method}.png'
            save_curve(curve, path, f'{label(method)}: training of the shipped prior '
                       f"({prior.metadata.get('iterations', len(curve))} meta-iterations)",
                       method)
            print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
