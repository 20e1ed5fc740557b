"""How long each command's `--help` takes (the target is under 0.5 s).

    .venv/bin/python bench/cli_help.py [--repeat 5]

Times `--help` of the installed executables (ros_ws/install/<pkg>/lib/<pkg>/<cmd>, what
`ros2 run <pkg> <cmd>` starts) and of `micrl <cmd> --help` and `micrl --help`, each run
``--repeat`` times in a fresh process; prints the median and the slowest wall time per
command line. Needs `make build`. Exits 1 if a `--help` fails or does not exit within 10 s.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))
from conftest import INSTALL, ros_env  # noqa: E402  (the environment setup.bash would set)

MICRL = ROOT / '.venv' / 'bin' / 'micrl'
#: package -> its console scripts (setup.py entry points)
EXECUTABLES = {
    'drone_sim': ('sim', 'fly'),
    'demo_recorder': ('record', 'generate', 'replay'),
    'micrl_planner': ('train', 'adapt', 'evaluate'),
}
MICRL_COMMANDS = ('sim', 'fly', 'record', 'generate', 'replay', 'train', 'adapt', 'evaluate',
                  'demo')
LIMIT_S = 0.5
TIMEOUT_S = 10.0
ENV = ros_env()


def command_lines() -> list[list[str]]:
    lines = [[str(INSTALL / pkg / 'lib' / pkg / cmd), '--help']
             for pkg, cmds in EXECUTABLES.items() for cmd in cmds]
    lines += [[str(MICRL), cmd, '--help'] for cmd in MICRL_COMMANDS]
    return lines + [[str(MICRL), '--help']]


def time_once(argv: list[str]) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=TIMEOUT_S, env=ENV)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f'{" ".join(argv)}: exit {done.returncode}: {done.stderr.strip()}')
    return wall


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--repeat', type=int, default=5, help='runs per command line')
    ns = p.parse_args(argv)
    slow = failed = 0
    print(f'{"command":<34} {"median s":>9} {"max s":>7}')
    for line in command_lines():
        name = ' '.join([pathlib.Path(line[0]).name, *line[1:-1]])
        try:
            times = [time_once(line) for _ in range(ns.repeat)]
        except subprocess.TimeoutExpired:
            print(f'{name + " --help":<34} did not exit within {TIMEOUT_S:.0f} s')
            failed += 1
            continue
        except (OSError, RuntimeError) as err:
            print(f'cli_help: {str(err).splitlines()[-1]}', file=sys.stderr)
            failed += 1
            continue
        med = statistics.median(times)
        slow += med >= LIMIT_S
        print(f'{name + " --help":<34} {med:9.3f} {max(times):7.3f}'
              + ('  (over 0.5 s)' if med >= LIMIT_S else ''))
    print(f'{slow} of {len(command_lines())} over {LIMIT_S} s (median), {failed} failed')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
