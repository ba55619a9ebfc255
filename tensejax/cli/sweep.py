"""``tensejax sweep``: a streamed, resumable sweep of the direct problem over an actuator grid."""

from __future__ import annotations

from .common import (
    InvalidInput,
    add_params,
    add_structure,
    finite_float,
    loads_from,
    params_from,
    positive_float,
    print_json,
    structure_from,
)


def _structure_sweep(args):
    """The solver and grid of ``--structure FILE --axis NAME FROM TO N ...`` (inputs not on an axis as described or
    set by --input)."""
    from ..analyses import sweep

    if not args.axis:
        raise InvalidInput("a structure's sweep needs --axis NAME FROM TO N (one per input to vary)")
    t, inputs, loads = structure_from(args)
    names, axes = [], []
    for name, a, b, n in args.axis:
        if name not in t.structure.input_names:
            raise InvalidInput(
                f"--axis: unknown input {name!r} (inputs: {', '.join(t.structure.input_names) or 'none'})"
            )
        try:
            axes.append((finite_float(a), finite_float(b), int(n)))
        except ValueError as err:
            raise InvalidInput(f"--axis {name}: {err}") from None
        names.append(name)
    held = {k: v for k, v in inputs.items() if k not in names}
    try:
        solver = sweep.structure(t, names, inputs=held, loads=loads, criterion=args.criterion)
        return solver, sweep.grid(axes, names)
    except ValueError as err:
        raise InvalidInput(str(err)) from None


def _cmd_sweep(args) -> int:
    from ..analyses import sweep
    from .progress import Progress

    if args.n < 1 or args.chunk < 1:
        raise InvalidInput("--n and --chunk must be >= 1")
    if args.rho_min > args.rho_max:
        raise InvalidInput(f"need --rho-min <= --rho-max, got {args.rho_min} > {args.rho_max}")
    explicit = [args.coordinator, args.num_processes, args.process_id]
    if any(v is not None for v in explicit):
        if any(v is None for v in explicit) or not 0 <= args.process_id < args.num_processes:
            raise InvalidInput("--coordinator, --num-processes N and --process-id I (0 <= I < N) go together")
    rank, size = sweep.initialize(args.coordinator, args.num_processes, args.process_id)
    if args.structure:
        solver, grid = _structure_sweep(args)
    else:
        forces, tripod = loads_from(args)
        solver = sweep.pups3(params_from(args), forces=forces, tripod=tripod, criterion=args.criterion)
        grid = sweep.actuator_grid(args.rho_min, args.rho_max, args.n)
    share = len(range(rank, sweep.chunk_count(grid.size, args.chunk), size))
    with Progress(f"sweep {rank + 1}/{size}" if size > 1 else "sweep", share) as bar:
        d = sweep.sweep(args.out, grid, solver, chunk=args.chunk, resume=args.resume, progress=bar.update)
    if args.json:
        print_json(d)
    else:
        who = f"process {rank + 1} of {size}: " if size > 1 else ""
        print(
            f"{who}{d['points']} points in {d['chunks']} chunk(s) of {d['chunk']}: {d['written']} written "
            f"({d['redone']} redone), {d['skipped']} verified and skipped, {d['seconds']:.1f} s, into {d['out']}"
        )
        print("statuses: " + ", ".join(f"{k} {v}" for k, v in d["statuses"].items()))
    return 0


def add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="streamed, resumable direct problem over an actuator grid, written to disk chunk by chunk",
        description="Solve the direct problem (Sec. 3.1, as `tensejax solve`) at every point of the n^3 grid of "
        "[rho-min, rho-max]^3 (index order rho1, rho2, rho3), --chunk points at a time, each chunk's results "
        "(every field of the equilibrium, statuses included) written to --out as it goes, with a manifest of "
        "SHA-256 checksums; memory does not grow with the grid. --resume continues a killed sweep (verified "
        "chunks kept, missing, half-written or corrupted ones recomputed); a folder holding a sweep of another "
        "grid, parameters or chunk size is refused. Under srun (SLURM), or with --coordinator, --num-processes "
        "and --process-id, the N processes share the chunks (jax.distributed). Read the results with "
        "tensejax.sweep.load(DIR). JSON keys: out, points, chunk, chunks, written, skipped, redone, complete, "
        "statuses, seconds, process_index, process_count. With --structure FILE and --axis NAME FROM TO N "
        "(repeatable): the same over the grid of a described structure's inputs (the others as described or set by "
        "--input; node loads by --force). Exit 0; 2 on invalid input or a refused folder.",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; shared by all processes)")
    p.add_argument("--resume", action="store_true", help="continue the sweep already in --out")
    p.add_argument("--rho-min", type=positive_float, default=1.5, help="shortest actuator length (default 1.5)")
    p.add_argument("--rho-max", type=positive_float, default=3.0, help="longest actuator length (default 3)")
    p.add_argument("--n", type=int, default=40, help="grid points per actuator (default 40: 64000 points)")
    p.add_argument("--chunk", type=int, default=4096, help="points per chunk file (default 4096)")
    add_params(p)
    p.add_argument(
        "--criterion", choices=["exact", "paper"], default="exact", help="stability criterion (default exact)"
    )
    add_structure(p)
    p.add_argument(
        "--axis",
        nargs=4,
        action="append",
        default=[],
        metavar=("NAME", "FROM", "TO", "N"),
        help="with --structure: a grid axis over an input (N values from FROM to TO); repeatable",
    )
    g = p.add_argument_group("multi-process runs (jax.distributed; SLURM's srun is detected without them)")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="address of process 0's coordinator")
    g.add_argument("--num-processes", type=int, metavar="N", help="number of processes")
    g.add_argument("--process-id", type=int, metavar="I", help="this process's index, 0 .. N-1")
    p.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    p.set_defaults(run=_cmd_sweep)
