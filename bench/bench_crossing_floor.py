"""The arithmetic floor of one crossing in-process (issue 27, "Find the floor"); reports, asserts nothing.

For the paper scenario at 20 m/s (smooth and rough road) and its ``modal_basis: converged`` variant:

* flops and bytes of each half per iteration and per crossing, counted from the shapes the solver actually used
  (the bridge and vehicle solves of one crossing are recorded, their window sizes and the tyres' on-deck ranges
  read from the model objects; the formulas are in :func:`bridge_cost` and :func:`vehicle_cost`);
* this machine's sustained single-core rates for the same kinds of operation (numpy multiply-add and mode sums
  over modes x samples, the all-pole filter of ``lfilter``, the small BLAS products), hence the floor and the
  achieved fraction of it;
* paired timings against a baseline commit (default 0cd1170, the issue's), each tree in its own subprocess with
  its own cwd and ``sys.path``, one BLAS thread (threadpoolctl), alternating; the results compared;
* cProfile of both trees on the rough road (top items, cumulative time by part, Python calls per crossing).

Run: .venv/bin/python bench/bench_crossing_floor.py [--baseline 0cd1170] [--rounds 15] [--converged-rounds 7]
The baseline's worktree is made under /tmp (``git worktree add``) and removed at the end if made here.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "msg_config" / "paper_three_span.yaml"
SPEED_M_S = 20.0
FLOAT_BYTES = 8
COMPLEX_BYTES = 16
#: The solver's branches (bridge_sim/response.py, vbi_common/lti.py): windows up to these sample counts take
#: the direct recurrences instead of the filters.
DIRECT_STEPS = 64
#: The first road seed of the cases that take a new seed for every crossing (a study's crossings do; the road
#: synthesis keeps its tiles between calls, so repeating one seed measures it warm).
FRESH_SEEDS_FROM = 1000


#: The tree's functions whose cumulative time the profile reports: the halves, the protocol and the set-up.
WHERE = ("solve", "vehicle_half", "traffic_surface", "on_surfaces", "approach_state", "plan_traffic",
         "crossing_windows", "run_in_process", "_open_window", "_advance", "_on_deflection", "_on_commit",
         "_check_loads", "deflection_residual", "accelerations", "keep", "states", "modal_forces", "propagate",
         "under_tyres", "_modal_filter", "response", "outputs")


# --- the worker: one tree, in its own process ---------------------------------------------------------------

def _worker(tree: str) -> None:
    sys.path.insert(0, tree)
    import numpy as np
    from threadpoolctl import threadpool_info, threadpool_limits

    from bridge_sim.response import BridgeHalf
    from vbi.coupling import build_crossing_model, solve_crossings
    from vbi_common.scenario import load_scenario
    from vehicle_sim.crossing import VehicleHalf

    limit = threadpool_limits(limits=1, user_api="blas")  # noqa: F841 (after the imports that load BLAS)
    models, cases, calls = {}, {}, []
    out = sys.stdout
    sys.stdout = sys.stderr  # anything the code prints stays off the answers
    bridge_solve, vehicle_solve = BridgeHalf.solve, VehicleHalf.solve

    def bridge(self, tyre_x_m, *args, **kwargs):
        """BridgeHalf.solve, timed; the window's size, the half and the tyre positions kept (for :func:`record`)."""
        begin = time.perf_counter()
        answer = bridge_solve(self, tyre_x_m, *args, **kwargs)
        calls.append(("bridge", time.perf_counter() - begin, np.shape(tyre_x_m)[1], self, tyre_x_m))
        return answer

    def vehicle(self, start, deflection_m, *args, **kwargs):
        begin = time.perf_counter()
        answer = vehicle_solve(self, start, deflection_m, *args, **kwargs)
        calls.append(("vehicle", time.perf_counter() - begin, np.shape(deflection_m)[1], None, None))
        return answer

    BridgeHalf.solve, VehicleHalf.solve = bridge, vehicle  # in this process only: the time inside each half

    seeds = iter(range(FRESH_SEEDS_FROM, FRESH_SEEDS_FROM + 10**9))

    def crossing(name):
        """One crossing of a case: the scenario's road seed, or a new seed each time (``fresh_seeds``)."""
        case = cases[name]
        calls.clear()
        seed = [next(seeds)] if case.get("fresh_seeds") else None
        return solve_crossings(models[case["scenario"]], [case["speed"]], seeds=seed, road_surface=case["road"])[0]

    def setup(request):
        for case in request["cases"]:
            if case["scenario"] not in models:
                models[case["scenario"]] = build_crossing_model(load_scenario(case["scenario"]))
            cases[case["name"]] = case
            crossing(case["name"])
        import bridge_sim.response
        import vbi.coupling
        return {"modules": [vbi.coupling.__file__, bridge_sim.response.__file__], "numpy": np.__version__,
                "blas_threads": sorted({info["num_threads"] for info in threadpool_info()
                                        if info["user_api"] == "blas"})}

    def timed(request):
        """Seconds of each crossing, and inside each half's solves."""
        samples = []
        for _ in range(request["reps"]):
            start = time.perf_counter()
            crossing(request["case"])
            total = time.perf_counter() - start
            samples.append({"crossing": total, **{half: sum(c[1] for c in calls if c[0] == half)
                                                  for half in ("bridge", "vehicle")}})
        return samples

    def record(request):
        """One crossing's bridge and vehicle solves (sizes, the tyres' on-deck samples) and the model's shapes."""
        result = crossing(request["case"])
        answer = []
        for half, _, samples, owner, tyre_x_m in calls:
            entry = {"half": half, "samples": int(samples)}
            if half == "bridge":
                x = np.asarray(tyre_x_m)
                on_deck = (x >= 0.0) & (x <= owner.model.length_m)
                entry["on_deck"] = [int(on_deck[:, :, tyre].any(axis=0).sum()) for tyre in range(x.shape[2])]
            answer.append(entry)
        model = models[cases[request["case"]]["scenario"]]
        crossing_x = next(owner for half, _, _, owner, _ in calls if half == "bridge")._crossing_x
        shapes_s = []
        for _ in range(5):  # the table BridgeHalf builds for a new speed (reused while the positions repeat)
            begin = time.perf_counter()
            model.bridge_system.path_shapes.along_tyres(crossing_x)
            shapes_s.append(time.perf_counter() - begin)
        discrete = getattr(model.integrators[0], "_discrete", None)
        modal = None if discrete is None else discrete._modal
        return {"calls": answer, "iterations": result.iterations, "windows": result.windows,
                "samples": int(result.times_s.size), "modes": model.modal_model.mode_count,
                "tyres": model.vehicle.tyre_count, "axles": len({float(x) for x in model.vehicle.tyre_x_offsets_m}),
                "x_functions": model.bridge_system.path_shapes.function_count,
                "states": model.vehicle.state_size, "dofs": model.vehicle.dof_count,
                "modal_coordinates": None if modal is None else int(modal[0].size),
                "tyre_shapes_s": statistics.median(shapes_s)}

    def results(request):
        result = crossing(request["case"])
        np.savez(request["path"], deflection=result.deflection_under_tyres_m, loads=result.tyre_loads_n,
                 af=result.amplification_factors)
        return {"path": request["path"]}

    def profile(request):
        import cProfile
        import pstats

        count = request["crossings"]
        profiler = cProfile.Profile()
        profiler.enable()
        for _ in range(count):
            crossing(request["case"])
        profiler.disable()
        stats = pstats.Stats(profiler)
        total = sum(entry[2] for entry in stats.stats.values())
        top = sorted(stats.stats.items(), key=lambda item: -item[1][2])[: request["top"]]
        where = sorted(((key, value) for key, value in stats.stats.items()
                        if key[2] in WHERE and key[0].startswith(tree) and "site-packages" not in key[0]),
                       key=lambda item: -item[1][3])[:16]
        return {"calls": stats.total_calls / count, "primitive_calls": stats.prim_calls / count,
                "total_s": total / count,
                "where": [{"function": f"{Path(key[0]).relative_to(tree)}:{key[2]}", "calls": value[1] / count,
                           "cumtime_s": value[3] / count} for key, value in where],
                "top": [{"function": pstats.func_std_string(key), "calls": value[1] / count,
                         "tottime_s": value[2] / count, "cumtime_s": value[3] / count} for key, value in top]}

    def rates(request):
        return machine_rates(request["modes"], request["samples"], request["coordinates"], request["inputs"],
                             request["tyres"], request["repeats"])

    commands = {"setup": setup, "time": timed, "record": record, "results": results, "profile": profile,
                "rates": rates}
    for line in sys.stdin:
        request = json.loads(line)
        if request["cmd"] == "quit":
            break
        out.write(json.dumps(commands[request["cmd"]](request)) + "\n")
        out.flush()


def machine_rates(modes: int, samples: int, coordinates: int, inputs: int, tyres: int, repeats: int) -> dict:
    """Sustained single-core flop rates (flop/s) for the kinds of operation of a crossing, at its sizes, and the
    cost of one small numpy call (s): medians of ``repeats``."""
    import numpy as np
    from scipy.signal import lfilter

    rng = np.random.default_rng(0)
    shapes = rng.standard_normal((modes, samples))
    other = rng.standard_normal((modes, samples))
    loads = rng.standard_normal(samples)
    accumulated = np.zeros((modes, samples))
    scratch = np.empty((modes, samples))
    series = rng.standard_normal(samples)
    complex_series = series + 1j * rng.standard_normal(samples)
    gains = rng.standard_normal((4 * coordinates, inputs))
    contact = rng.standard_normal((inputs, samples))
    outputs = rng.standard_normal((tyres, coordinates)) + 1j * rng.standard_normal((tyres, coordinates))
    modal = rng.standard_normal((coordinates, samples)) + 1j * rng.standard_normal((coordinates, samples))
    square = rng.standard_normal((256, 256))
    tiny, zero = np.ones(1), np.zeros(1)

    def multiply_add():
        np.multiply(shapes, loads, out=scratch)
        accumulated.__iadd__(scratch)

    def small_call():
        np.add(tiny, zero, out=tiny)

    kernels = {  # name: (function, flops per call)
        "multiply_add": (multiply_add, 2 * modes * samples),
        "mode_sum": (lambda: np.einsum("mn,mn->n", shapes, other), 2 * modes * samples),
        "recurrence_real": (lambda: lfilter([1.0], [1.0, -1.99, 0.995], series), 4 * samples),
        "recurrence_complex": (lambda: lfilter([1.0], [1.0, -(0.99 + 0.1j)], complex_series), 8 * samples),
        "gemm_small": (lambda: gains @ contact, 2 * gains.shape[0] * inputs * samples),
        "gemm_complex": (lambda: outputs @ modal, 8 * tyres * coordinates * samples),
        "gemm_256": (lambda: square @ square, 2 * 256**3),
        "numpy_call": (small_call, 0),
    }
    answer = {}
    for name, (function, flops) in kernels.items():
        function()
        inner = 200 if name == "numpy_call" else 1
        seconds = []
        for _ in range(repeats):
            begin = time.perf_counter()
            for _ in range(inner):
                function()
            seconds.append((time.perf_counter() - begin) / inner)
        best = statistics.median(seconds)
        answer[name] = best if flops == 0 else flops / best
    return answer


# --- the counts ---------------------------------------------------------------------------------------------

def bridge_cost(call: dict, modes: int, tyres: int) -> dict:
    """Flops and compulsory bytes (each operand read once, each result written once, kernels as separated
    today) of one bridge solve over S samples with n_l samples of tyre l on the deck:

    * modal forces F = sum_l Phi(x_l) P_l: a multiply and an add per mode and on-deck tyre sample;
    * the recursive modal filters: the all-pole pair y_k = F_k + s y_{k-1} - p y_{k-2} (2 multiplies, 2 adds
      per mode and sample), then the three-tap numerators for T and T' (3 multiplies, 2 adds each: 10); a
      window of at most DIRECT_STEPS samples runs the complex recurrence instead (8, and 9 for its forcing and
      T');
    * under the tyres: w, sum Phi T' and sum dPhi/dx T (2 flops per mode each), times x' and the add: 6 M + 2
      per on-deck tyre sample.
    (The protocol's convergence residual, 5 flops per sample and tyre, is outside the half: negligible.)"""
    samples, on_deck = call["samples"], sum(call["on_deck"])
    direct = samples <= DIRECT_STEPS
    return {
        "modal_forces": (2 * modes * on_deck, FLOAT_BYTES * (modes * on_deck + on_deck + modes * samples)),
        "modal_recurrence": ((8 if direct else 4) * modes * samples, FLOAT_BYTES * 2 * modes * samples),
        "modal_outputs": ((9 if direct else 10) * modes * samples, FLOAT_BYTES * 3 * modes * samples),
        "under_tyres": ((6 * modes + 2) * on_deck, FLOAT_BYTES * (4 * modes * on_deck + 3 * on_deck)),
    }


def vehicle_cost(call: dict, info: dict) -> dict:
    """Flops and compulsory bytes of one vehicle solve over S samples (T tyres, m = 2T contact inputs, c complex
    modal coordinates of the exact first-order hold, n states):

    * contact input u = w + r, u' = w' + r' (1 add each per tyre sample);
    * the hold's forcing G0 w_k + G1 w_k+1 as one real product (4c x m by m x S) and the two adds forming its
      Re and Im parts;
    * the complex one-pole recurrences z_k+1 = a z_k + f_k (a complex multiply-add, 8 flops);
    * the loads P = -(N + Re(C V z) + D w): Re of a complex product (4 per coordinate), D w (2 m per tyre),
      the static add and the sign (2 per tyre).
    A window of at most DIRECT_STEPS samples (or no modal form) runs the real recurrence: 2 n^2 per step plus
    the hold's 4 n m, and the outputs' 2 T (n + m + 1)."""
    samples, tyres, states = call["samples"], info["tyres"], info["states"]
    inputs, coordinates = 2 * tyres, info["modal_coordinates"]
    cost = {"contact_input": (2 * tyres * samples, FLOAT_BYTES * 6 * tyres * samples)}
    if coordinates is None or samples <= DIRECT_STEPS:
        cost["hold_forcing"] = (4 * states * inputs * samples, FLOAT_BYTES * (inputs + states) * samples)
        cost["recurrence"] = (2 * states * states * samples, FLOAT_BYTES * 2 * states * samples)
        cost["tyre_loads"] = (2 * tyres * (states + inputs + 1) * samples,
                              FLOAT_BYTES * (states + inputs + tyres) * samples)
        return cost
    cost["hold_forcing"] = ((8 * inputs + 2) * coordinates * samples,
                            FLOAT_BYTES * inputs * samples + COMPLEX_BYTES * coordinates * samples)
    cost["recurrence"] = (8 * coordinates * samples, COMPLEX_BYTES * 2 * coordinates * samples)
    cost["tyre_loads"] = ((4 * coordinates + 2 * inputs + 2) * tyres * samples,
                          COMPLEX_BYTES * coordinates * samples + FLOAT_BYTES * (inputs + tyres) * samples)
    return cost


def once_cost(record: dict, on_deck: list[int], samples: int) -> dict:
    """Work outside the iteration: the shapes under the tyres (per new speed: the table is reused while the
    positions repeat), i.e. per axle the cubic Hermite weights (12) and the sparse product (4 x 2I, 2 each) per
    sample, then per tyre [Phi; dPhi/dx] = blockdiag(C^T, C^T) [phi, phi'] (2M x 2I by 2I x n_l); and at the
    commit the vehicle's states Re(V z) (4 per state and coordinate) and accelerations ([A_q, B_q] [x; w])."""
    modes, functions, tyres = record["modes"], record["x_functions"], record["tyres"]
    axle_samples = sum(on_deck) * record["axles"] // tyres
    shapes = ((12 + 16 * functions) * axle_samples + 8 * modes * functions * sum(on_deck),
              FLOAT_BYTES * (4 * functions * axle_samples + 2 * modes * sum(on_deck)))
    states, coordinates = record["states"], record["modal_coordinates"] or record["states"]
    commit = ((4 * states * coordinates + 2 * (states + 2 * tyres) * record["dofs"]) * samples,
              FLOAT_BYTES * (2 * states + 2 * tyres + record["dofs"]) * samples + COMPLEX_BYTES * coordinates * samples)
    return {"tyre_shapes (per new speed)": shapes, "vehicle commit": commit}


def crossing_counts(record: dict) -> dict:
    """Per half: flops and bytes per kernel summed over the crossing's solves, and those of one iteration of the
    contact window (the largest bridge window and a vehicle solve of its size)."""
    calls = record["calls"]
    modes, tyres = record["modes"], record["tyres"]
    halves = {"bridge": {}, "vehicle": {}}
    for call in calls:
        cost = bridge_cost(call, modes, tyres) if call["half"] == "bridge" else vehicle_cost(call, record)
        for kernel, (flops, size) in cost.items():
            total = halves[call["half"]].setdefault(kernel, [0, 0])
            total[0] += flops
            total[1] += size
    contact = max((c for c in calls if c["half"] == "bridge"), key=lambda c: c["samples"])
    iteration = {"bridge": bridge_cost(contact, modes, tyres),
                 "vehicle": vehicle_cost({"samples": contact["samples"]}, record)}
    return {"crossing": halves, "iteration": iteration, "contact_samples": contact["samples"],
            "once": once_cost(record, contact["on_deck"], record["samples"]), "on_deck": contact["on_deck"],
            "solves": {half: sum(c["half"] == half for c in calls) for half in halves}}


#: The rate of each kernel's kind of operation (keys of :func:`machine_rates`).
KIND = {"modal_forces": "multiply_add", "modal_recurrence": "recurrence_real", "modal_outputs": "multiply_add",
        "under_tyres": "mode_sum",
        "contact_input": "multiply_add", "hold_forcing": "gemm_small", "recurrence": "recurrence_complex",
        "tyre_loads": "gemm_complex"}


def floors(kernels: dict, rates: dict) -> tuple[float, float]:
    """Seconds: (A) every flop at the vectorised multiply-add rate (numpy over modes x samples); (B) each kernel
    at the rate of its own kind as today's building blocks run it (the recurrences at lfilter's)."""
    flops = sum(value[0] for value in kernels.values())
    return flops / rates["multiply_add"], sum(value[0] / rates[KIND[name]] for name, value in kernels.items())


# --- the driver ---------------------------------------------------------------------------------------------

class Worker:
    """A tree's worker process: JSON requests on its stdin, answers on its stdout."""

    def __init__(self, tree: Path):
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=str(tree))
        self.tree = tree
        self.process = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker", str(tree)],
                                        cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def ask(self, cmd: str, **fields):
        self.process.stdin.write(json.dumps({"cmd": cmd, **fields}) + "\n")
        self.process.stdin.flush()
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker of {self.tree} stopped (its stderr is above)")
        return json.loads(line)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
            self.process.stdin.close()
            self.process.wait(timeout=60)


def worktree(commit: str) -> tuple[Path, bool]:
    """The baseline's worktree under /tmp (made if missing; True if made here)."""
    path = Path(tempfile.gettempdir()) / f"vbi-{commit}"
    if path.exists():
        return path, False
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(path), commit], check=True,
                   stdout=subprocess.DEVNULL)
    return path, True


def describe_tree(tree: Path) -> str:
    """The tree's commit, and how many of its solver files differ from it (work in progress)."""
    def git(*args):
        return subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True).stdout.strip()
    changed = git("status", "--short", "--", "vbi", "bridge_sim", "vehicle_sim", "vbi_common").splitlines()
    return f"{git('rev-parse', '--short', 'HEAD')}" + (f" + {len(changed)} modified solver files" if changed else "")


def scenario_files(directory: Path) -> dict:
    """The paper scenario, and its copy with ``modal_basis: converged``."""
    import yaml

    data = yaml.safe_load(SCENARIO.read_text())
    data["bridge"]["modal_basis"] = "converged"
    converged = directory / "paper_three_span_converged.yaml"
    converged.write_text(yaml.safe_dump(data, sort_keys=False))
    return {"paper": str(SCENARIO), "converged": str(converged)}


def relative_difference(current: str, baseline: str) -> dict:
    import numpy as np

    a, b = np.load(current), np.load(baseline)
    return {key: float(np.abs(a[key] - b[key]).max() / np.abs(b[key]).max()) for key in ("deflection", "loads", "af")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="0cd1170", help="commit to compare with (a worktree under /tmp)")
    parser.add_argument("--current", default=str(REPO), help="tree to measure (default: this checkout)")
    parser.add_argument("--rounds", type=int, default=15, help="paired rounds per paper-basis case")
    parser.add_argument("--converged-rounds", type=int, default=7)
    parser.add_argument("--reps", type=int, default=3, help="crossings per timed run, paper basis (median)")
    parser.add_argument("--profile-crossings", type=int, default=20)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.worker:
        return _worker(arguments.worker)
    base_tree, made = worktree(arguments.baseline)
    workers = {}
    try:
        with tempfile.TemporaryDirectory() as directory:
            run(arguments, Path(directory), base_tree, workers)
    finally:
        for worker in workers.values():
            worker.close()
        if made:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base_tree)], check=True)


def median(values) -> float:
    return statistics.median(list(values))


def run(arguments, directory: Path, base_tree: Path, workers: dict) -> None:
    files = scenario_files(directory)
    cases = [{"name": f"{basis}/{road}", "scenario": files[basis], "speed": SPEED_M_S, "road": road}
             for basis in ("paper", "converged") for road in ("smooth", "rough")]
    cases.insert(2, {"name": "paper/rough, new seeds", "scenario": files["paper"], "speed": SPEED_M_S,
                     "road": "rough", "fresh_seeds": True})
    workers["current"], workers["baseline"] = Worker(Path(arguments.current)), Worker(base_tree)
    for name, worker in workers.items():
        setup = worker.ask("setup", cases=cases)
        print(f"{name}: {worker.tree} at {describe_tree(worker.tree)}, imports {', '.join(setup['modules'])} "
              f"(numpy {setup['numpy']}, BLAS threads {setup['blas_threads']})")
    current, baseline = workers["current"], workers["baseline"]
    records = {case["name"]: current.ask("record", case=case["name"]) for case in cases}
    base_iterations = {case["name"]: baseline.ask("record", case=case["name"])["iterations"] for case in cases}
    counts = {name: crossing_counts(record) for name, record in records.items()}
    rate_sizes = {}
    for name, record in records.items():
        rate_sizes.setdefault(name.split("/")[0], dict(
            modes=record["modes"], samples=counts[name]["contact_samples"],
            coordinates=record["modal_coordinates"] or record["states"], inputs=2 * record["tyres"],
            tyres=record["tyres"], repeats=7))

    started = time.strftime("%H:%M:%S", time.gmtime())
    load = [os.getloadavg()[0]]
    rates = {basis: [] for basis in rate_sizes}
    paired = {case["name"]: [] for case in cases}
    for index in range(max(arguments.rounds, arguments.converged_rounds)):
        for basis, sizes in rate_sizes.items():
            rates[basis].append(current.ask("rates", **sizes))
        for case in cases:
            paper = case["name"].startswith("paper")
            if index >= (arguments.rounds if paper else arguments.converged_rounds):
                continue
            order = ("baseline", "current") if index % 2 == 0 else ("current", "baseline")
            runs = {who: workers[who].ask("time", case=case["name"], reps=arguments.reps if paper else 1)
                    for who in order}
            pair = {who: {key: median(run[key] for run in samples) for key in samples[0]}
                    for who, samples in runs.items()}
            pair["rates"] = rates[case["name"].split("/")[0]][-1]
            paired[case["name"]].append(pair)
        load.append(os.getloadavg()[0])
    print(f"\npaired rounds {started}-{time.strftime('%H:%M:%S', time.gmtime())} UTC, load average (1 min) "
          f"{min(load):.2f}-{max(load):.2f}")
    report_rates(rates)
    for case in cases:
        name = case["name"]
        report_counts(name, records[name], counts[name], base_iterations[name], paired[name])
    report_pairs(paired, arguments)

    print("\nresults, current against baseline (max |difference| / max |baseline|)")
    for case in (case for case in cases if not case.get("fresh_seeds")):
        paths = [str(directory / f"{who}-{case['name'].replace('/', '-')}.npz") for who in ("current", "baseline")]
        current.ask("results", case=case["name"], path=paths[0])
        baseline.ask("results", case=case["name"], path=paths[1])
        difference = relative_difference(*paths)
        print(f"  {case['name']}: " + ", ".join(f"{key} {value:.1e}" for key, value in difference.items()))

    for name, who in (("paper/rough", "current"), ("paper/rough", "baseline"), ("paper/rough, new seeds", "current"),
                      ("paper/rough, new seeds", "baseline"), ("converged/rough", "current")):
        paper = name.startswith("paper")
        crossings = arguments.profile_crossings if paper else max(3, arguments.profile_crossings // 5)
        report_profile(name, who, workers[who].ask("profile", case=name, crossings=crossings, top=15), crossings)


def report_rates(rates: dict) -> None:
    print("\nmachine rates, one core, at each basis's contact-window sizes (median over the rounds of medians of 7)")
    print("| basis | " + " | ".join(next(iter(rates.values()))[0]) + " |")
    print("| --- " * (1 + len(next(iter(rates.values()))[0])) + "|")
    for basis, rounds in rates.items():
        cells = []
        for kernel in rounds[0]:
            value = median(r[kernel] for r in rounds)
            cells.append(f"{value * 1e6:.2f} us" if kernel == "numpy_call" else f"{value / 1e9:.2f} Gflop/s")
        print(f"| {basis} | " + " | ".join(cells) + " |")


def report_counts(name: str, record: dict, counts: dict, base_iterations: int, pairs: list) -> None:
    print(f"\n{name}: {record['modes']} modes, {record['tyres']} tyres on {record['axles']} axles, "
          f"{record['x_functions']} x functions, vehicle {record['states']} states "
          f"({record['modal_coordinates']} complex modal coordinates), {record['samples']} samples, contact "
          f"window {counts['contact_samples']} samples (on deck per tyre {counts['on_deck']}), "
          f"{record['windows']} windows, {record['iterations']} iterations (baseline {base_iterations}); "
          f"solves per crossing {counts['solves']}; the shapes under the tyres for a new speed "
          f"{1e3 * record['tyre_shapes_s']:.1f} ms (median of 5)")
    print("| half | kernel | Mflop per iteration | MB per iteration | Mflop per crossing | MB per crossing |")
    print("| --- | --- | --- | --- | --- | --- |")
    for half in ("bridge", "vehicle"):
        for kernel, (flops, size) in counts["crossing"][half].items():
            per = counts["iteration"][half][kernel]
            print(f"| {half} | {kernel} | {per[0] / 1e6:.3f} | {per[1] / 1e6:.3f} | {flops / 1e6:.3f} | "
                  f"{size / 1e6:.2f} |")
    for kernel, (flops, size) in counts["once"].items():
        print(f"| outside | {kernel} | | | {flops / 1e6:.3f} | {size / 1e6:.2f} |")
    print("| part | Mflop per crossing | floor A ms | floor B ms | current ms | achieved A / B | baseline ms "
          "| achieved A / B | best of the rounds: current ms, achieved A |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for part in ("bridge", "vehicle", "crossing"):
        kernels = counts["crossing"][part] if part != "crossing" else \
            {**counts["crossing"]["bridge"], **counts["crossing"]["vehicle"]}
        flops = sum(value[0] for value in kernels.values())
        rows = [(floors(kernels, pair["rates"]), pair["current"][part], pair["baseline"][part]) for pair in pairs]
        floor_a, floor_b = median(r[0][0] for r in rows), median(r[0][1] for r in rows)
        cells = []
        for who in (1, 2):
            cells.append(f"{1e3 * median(r[who] for r in rows):.1f}")
            cells.append(f"{median(r[0][0] / r[who] for r in rows):.0%} / {median(r[0][1] / r[who] for r in rows):.0%}")
        best = min(pair["current"][part] for pair in pairs)
        best_floor = flops / max(pair["rates"]["multiply_add"] for pair in pairs)
        cells.append(f"{1e3 * best:.1f}, {best_floor / best:.0%}")
        print(f"| {part} | {flops / 1e6:.2f} | {1e3 * floor_a:.2f} | {1e3 * floor_b:.2f} | " + " | ".join(cells) + " |")


def report_pairs(paired: dict, arguments) -> None:
    print(f"\npaired timing: medians of {arguments.rounds} (paper) / {arguments.converged_rounds} (converged) "
          f"alternating pairs, a run the median of {arguments.reps} / 1 crossings; 'rest' = crossing - halves")
    print("| case | baseline ms (bridge / vehicle / rest) | current ms (bridge / vehicle / rest) "
          "| baseline / current (range) | fastest run: baseline / current ms |")
    print("| --- | --- | --- | --- | --- |")
    for name, pairs in paired.items():
        ratios = sorted(p["baseline"]["crossing"] / p["current"]["crossing"] for p in pairs)
        cells = []
        for who in ("baseline", "current"):
            parts = [median(p[who][k] for p in pairs) for k in ("crossing", "bridge", "vehicle")]
            rest = median(p[who]["crossing"] - p[who]["bridge"] - p[who]["vehicle"] for p in pairs)
            cells.append(f"{1e3 * parts[0]:.1f} ({1e3 * parts[1]:.1f} / {1e3 * parts[2]:.1f} / {1e3 * rest:.1f})")
        fastest = [1e3 * min(p[who]["crossing"] for p in pairs) for who in ("baseline", "current")]
        print(f"| {name} | {cells[0]} | {cells[1]} | {median(ratios):.2f}x ({ratios[0]:.2f}-{ratios[-1]:.2f}) | "
              f"{fastest[0]:.1f} / {fastest[1]:.1f} |")


def report_profile(name: str, who: str, profile: dict, crossings: int) -> None:
    print(f"\ncProfile, {who}, {name}, {crossings} crossings: {profile['calls']:,.0f} calls per crossing "
          f"({profile['primitive_calls']:,.0f} primitive), {1e3 * profile['total_s']:.1f} ms per crossing profiled")
    print("| function | calls per crossing | tottime ms | % | cumtime ms |")
    print("| --- | --- | --- | --- | --- |")
    for item in profile["top"]:
        print(f"| {item['function']} | {item['calls']:.0f} | {1e3 * item['tottime_s']:.2f} | "
              f"{item['tottime_s'] / profile['total_s']:.0%} | {1e3 * item['cumtime_s']:.2f} |")
    print("cumulative, by part: " + "; ".join(
        f"{item['function']} x{item['calls']:.0f} {1e3 * item['cumtime_s']:.1f} ms "
        f"({item['cumtime_s'] / profile['total_s']:.0%})" for item in profile["where"]))


if __name__ == "__main__":
    main()
