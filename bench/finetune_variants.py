"""
The paper's real-robot ablation on the stand-in robot: each variant fine-tuned from its weights.

Each ``LABEL=CHECKPOINT`` (sim-trained weights of one variant; the checkpoint names the variant)
is played frozen and fine-tuned by ``bench/finetune_gap.py`` once per ``--seeds`` seed, with the
same world, robot, episode count and learner settings for all (``--in-process`` by default: the
learner core without ROS, one simulated robot; ``--through-nodes`` runs the ROS stack instead,
much slower). The runs go ``--jobs`` at a time, each its own process, and each run's JSON line
is kept in ``--out`` (``LABEL_seedS.json``; a run whose file exists is not played again, so an
interrupted ablation resumes; one written with other settings is refused).

Written: per variant, mean ± std across seeds of the goals over all episodes and over the last
10, frozen and fine-tuned, how many seeds kept every window within one episode of frozen, and
the gate's rollbacks, as a Markdown table; ``--plot`` draws the episode reward (the paper's:
+1 per step alive, the goal reward on arrival; rolling over 10) against the episode, mean and
a band of one std across seeds, fine-tuned solid, frozen dashed, as the paper's figure; the last
line is one JSON object with every run's summary.

Example: ``python bench/finetune_variants.py --seeds 0 1 2 --out runs/lab_variants
--plot bench/figures/lab_variants.png ma_ac_ar=macn_nav/weights/circuit.safetensors
ac=runs/circuit/ac/last.safetensors``.
"""

import argparse
from concurrent.futures import ThreadPoolExecutor
import json
from pathlib import Path
import subprocess
import sys

from finetune_gap import ROLLING, rolling
from macn_nav.atomic import write_atomically
from macn_nav.training.summary import mean_std
import numpy as np

GAP_SCRIPT = Path(__file__).resolve().parent / 'finetune_gap.py'


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('variants', nargs='+', metavar='LABEL=CHECKPOINT')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--episodes', type=int, default=30)
    parser.add_argument('--world', default='lab')
    parser.add_argument('--randomization', default='real_scarab')
    parser.add_argument('--learner-param', action='append', default=[], metavar='NAME:=VALUE')
    parser.add_argument('--through-nodes', action='store_true',
                        help='run the ROS stack (finetune_gap without --in-process)')
    parser.add_argument('--jobs', type=int, default=2, help='runs at a time')
    parser.add_argument('--out', type=Path, required=True, help='where the JSON of the runs go')
    parser.add_argument('--plot', type=Path, help='PNG of the episode reward bands')
    args = parser.parse_args(argv)
    args.variants = [parse_variant(text) for text in args.variants]
    return args


def parse_variant(text):
    label, equals, checkpoint = text.partition('=')
    if not equals or not label or not checkpoint:
        raise SystemExit(f'expected LABEL=CHECKPOINT, got {text!r}')
    if not Path(checkpoint).is_file():
        raise SystemExit(f'{label}: no checkpoint at {checkpoint}')
    return label, checkpoint


def run_settings(args, checkpoint, seed) -> dict:
    """Return the fields of finetune_gap's JSON line that a run's result depends on."""
    return {'world': args.world, 'checkpoint': str(Path(checkpoint).resolve()), 'seed': seed,
            'episodes': args.episodes, 'randomization': args.randomization,
            'in_process': not args.through_nodes, 'learner_params': args.learner_param}


def play(args, label, checkpoint, seed):
    """Run one frozen + fine-tuned pair; return its JSON summary (kept in ``--out``)."""
    path = args.out / f'{label}_seed{seed}.json'
    settings = run_settings(args, checkpoint, seed)
    if path.exists():  # finished by an earlier run of this ablation: read back, if alike
        result = json.loads(path.read_text())
        if {name: result.get(name) for name in settings} != settings:
            raise SystemExit(f'{path} was written with other settings; choose another --out')
        return result
    command = [sys.executable, str(GAP_SCRIPT), '--checkpoint', checkpoint,
               '--episodes', str(args.episodes), '--seed', str(seed), '--world', args.world,
               '--randomization', args.randomization]
    command += [] if args.through_nodes else ['--in-process']
    for param in args.learner_param:
        command += ['--learner-param', param]
    log = args.out / f'{label}_seed{seed}.log'
    with open(log, 'w') as stream:
        finished = subprocess.run(command, stdout=stream, stderr=subprocess.STDOUT)
    lines = log.read_text().splitlines()
    if finished.returncode != 0 or not lines:
        raise SystemExit(f'{label} seed {seed} failed ({finished.returncode}); see {log}')
    result = json.loads(lines[-1])
    write_atomically(path, json.dumps(result) + '\n')
    return result


def goals(run, name, last=None):
    outcomes = run[name]['outcomes'][-last:] if last else run[name]['outcomes']
    return sum(outcome == 'goal' for outcome in outcomes)


def table(results):
    """Write the Markdown table: one row per variant, mean ± std across its seeds."""
    lines = [f'| variant | seeds | frozen goals | fine-tuned goals | frozen goals, last '
             f'{ROLLING} | fine-tuned goals, last {ROLLING} | never worse | rollbacks |',
             '|---|---:|---:|---:|---:|---:|---:|---:|']
    for label, runs in results.items():
        rollbacks = [run['finetune']['learner']['counters'].get('rollbacks', 0) for run in runs]
        lines.append('| ' + ' | '.join([
            label, str(len(runs)),
            mean_std([goals(run, 'frozen') for run in runs], 1),
            mean_std([goals(run, 'finetune') for run in runs], 1),
            mean_std([goals(run, 'frozen', ROLLING) for run in runs], 1),
            mean_std([goals(run, 'finetune', ROLLING) for run in runs], 1),
            f'{sum(run["never_worse"] for run in runs)} of {len(runs)}',
            ' / '.join(str(int(count)) for count in rollbacks)]) + ' |')
    return '\n'.join(lines)


def plot(results, randomization, path):
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, axis = pyplot.subplots(figsize=(7, 4))
    for index, (label, runs) in enumerate(results.items()):
        colour = f'C{index}'
        for name, style in (('finetune', '-'), ('frozen', '--')):
            curves = np.array([rolling(run[name]['rewards']) for run in runs])
            mean, std = curves.mean(axis=0), curves.std(axis=0)
            episodes = np.arange(1, curves.shape[1] + 1)
            axis.plot(episodes, mean, style, color=colour,
                      label=f'{label} {"fine-tuned" if name == "finetune" else "frozen"}')
            if name == 'finetune':
                axis.fill_between(episodes, mean - std, mean + std, color=colour, alpha=0.2)
    axis.set_xlabel(f'episode on the {randomization} robot')
    axis.set_ylabel(f'episode reward (rolling {ROLLING}), mean ± std over seeds')
    axis.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)


def main(argv=None):
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(label, checkpoint, seed) for label, checkpoint in args.variants
            for seed in args.seeds]
    with ThreadPoolExecutor(args.jobs) as pool:
        runs = list(pool.map(lambda job: play(args, *job), jobs))
    results = {label: [run for (name, _, _), run in zip(jobs, runs) if name == label]
               for label, _ in args.variants}
    print(table(results))
    if args.plot:
        plot(results, args.randomization, args.plot)
    print(json.dumps({label: [{'seed': run['seed'], 'checkpoint': run['checkpoint'],
                               'frozen': run['frozen'], 'finetune': run['finetune'],
                               'windows': run['windows'], 'never_worse': run['never_worse']}
                              for run in runs] for label, runs in results.items()}))


if __name__ == '__main__':
    main()
