"""`granshear prepare`: equilibrium hard-sphere states at phi_g by swap Monte Carlo."""
from __future__ import annotations

__all__ = ["add_parsers"]


def cmd_prepare(args):
    from .packing import BidisperseDiameters, PowerLawDiameters
    from .store import Store
    from .swapmc import equilibrate

    if args.distribution == "bidisperse":
        dist = BidisperseDiameters(1.4)
    else:
        dist = PowerLawDiameters(power=3.0 if args.d == 3 else 2.0, ratio=0.45,
                                 n_species=None if args.species == 0 else args.species)
    store = Store(args.out)  # fails early with a clear message if unwritable / not a store
    name = args.name if args.name is not None else f"phig{args.phi_g:g}_n{args.n}_d{args.d}_s{args.seed}"
    if args.swap_window < 0:
        raise ValueError(f"--swap-window must be >= 0 (0: any pair), got {args.swap_window!r}")
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1 sweep, got {args.checkpoint_every!r}")
    if not args.checkpoint_seconds > 0:
        raise ValueError(f"--checkpoint-seconds must be > 0, got {args.checkpoint_seconds!r}")
    from .cli import refuse_existing_run

    if args.min_tau is not None:
        return _prepare_chain(args, dist, store, name)
    if args.rule is not None or args.max_sweeps is not None:
        raise ValueError("--rule and --max-sweeps belong to a chain judged by its rule: give --min-tau as well")
    if store.has_run(name) and store.run_attrs(name).get("kind") != "swapmc":
        refuse_existing_run(store, name, "swapmc", args.overwrite)
    res = equilibrate(args.n, args.d, args.phi_g, args.sweeps, seed=args.seed, swap_fraction=args.swap_fraction,
                      swap_window=args.swap_window if args.swap_window > 0 else None, distribution=dist,
                      tune_sweeps=args.tune_sweeps, store=store, run_name=name,
                      checkpoint_every=args.checkpoint_every, checkpoint_seconds=args.checkpoint_seconds,
                      resume=not args.no_resume, overwrite=args.overwrite, progress=not args.quiet)
    many = "yes" if res.lasted_many_tau else "NO (run longer)"
    print(f"phi_g = {res.packing.phi:.6f}  N = {res.packing.n}  d = {res.packing.d}\n"
          f"Z = beta P / rho = {res.compressibility:.4f} +- {res.compressibility_error:.4f} "
          f"(fluid EOS {res.reference_z:.4f})\n"
          f"acceptance: displacement {res.acceptance['displacement']:.3f}, swap {res.acceptance['swap']:.3f}\n"
          f"tau_alpha = {res.tau_alpha:.4g} sweeps; production = {res.n_tau:.3g} tau_alpha; "
          f"lasted many tau_alpha: {many}\n"
          f"stored as packing '{name}' in {args.out} (run '{name}': log, final state, MSD/F_s arrays)")


def _prepare_chain(args, dist, store, name):
    """--min-tau: `equilibrate_until` in chunks, judged by --rule (settled-eos-v1: against the
    bracketed Z tabulated in granshear.swapmc.eos, the default size distribution only)."""
    from .swapmc import equilibrate_until
    from .swapmc.eos import eos_rule

    from .pipeline import MAX_SWEEPS_FACTOR

    window = args.swap_window if args.swap_window > 0 else None
    rule = args.rule or "settled-v2"
    if rule == "settled-eos-v1":
        if args.distribution != "powerlaw" or args.species != 64:
            raise ValueError("--rule settled-eos-v1: the bracketed Z is tabulated for the default size distribution "
                             "(--distribution powerlaw --species 64) only")
        rule = eos_rule(args.n, args.d, args.phi_g, window)
    max_sweeps = args.max_sweeps if args.max_sweeps is not None else MAX_SWEEPS_FACTOR * args.sweeps
    if max_sweeps < args.sweeps:
        raise ValueError(f"--max-sweeps ({max_sweeps}) must be >= --sweeps ({args.sweeps}), the first chunk")
    r = equilibrate_until(args.n, args.d, args.phi_g, args.min_tau, seed=args.seed, swap_fraction=args.swap_fraction,
                          swap_window=window, distribution=dist, first_sweeps=args.sweeps, tune_sweeps=args.tune_sweeps, max_sweeps=max_sweeps, rule=rule,
                          store=store, run_name=name, checkpoint_every=args.checkpoint_every,
                          checkpoint_seconds=args.checkpoint_seconds, overwrite=args.overwrite,
                          progress=not args.quiet)
    print(f"{'PASSED' if r.success else 'REFUSED'}: {r.message}\n"
          f"chain '{name}' in {args.out}: {len(r.chunks)} chunks ({name}.00, ...), {r.sweeps} sweeps; "
          f"final state = the last chunk's")
    if not r.success:  # (exit 1: stored, not equilibrated; the same command with a larger --max-sweeps continues)
        raise SystemExit(1)


def add_parsers(sub):
    """Register the ``prepare`` subcommand."""
    from .validate import MAX_PARTICLES, arg_int, arg_range

    p = sub.add_parser("prepare", help="equilibrate hard spheres/disks at phi_g by swap Monte Carlo",
                       description="Grow an overlap-free state at exactly phi_g, tune the displacement, run a "
                                   "production swap-MC chain (detailed balance) and store the final packing with its "
                                   "provenance, pressure Z and MSD/F_s diagnostics. Checkpoints every "
                                   "--checkpoint-every sweeps or --checkpoint-seconds; the same command "
                                   "continues a killed run (the same Markov chain, bit for bit).")
    p.add_argument("--phi-g", type=arg_range(0, 1, lo_open=True, hi_open=True), required=True,
                   help="packing fraction phi_g (3D: <= 0.66)")
    p.add_argument("--n", type=arg_int(2, MAX_PARTICLES), default=1000, help="number of particles (default 1000)")
    p.add_argument("--d", type=int, default=3, choices=(2, 3), help="dimension (default 3)")
    p.add_argument("--seed", type=arg_int(0), default=0)
    p.add_argument("--sweeps", type=arg_int(1), default=20000, help="production sweeps (N attempted moves each)")
    p.add_argument("--tune-sweeps", type=arg_int(0), default=None, help="equilibration sweeps with delta tuning "
                                                                 "(default max(100, sweeps/5))")
    p.add_argument("--swap-fraction", type=arg_range(0, 1), default=0.2,
                   help="probability of a swap move, in [0, 1] (default 0.2)")
    p.add_argument("--swap-window", type=arg_range(0), default=0.0,
                   help="swap only pairs with |D_i - D_j| below this (mean diameters; a symmetric proposal, "
                        "detailed balance holds); 0: any pair (default, Berthier et al. 2016)")
    p.add_argument("--distribution", choices=("powerlaw", "bidisperse"), default="powerlaw",
                   help="P(D) ~ D^-3 (3D) / D^-2 (2D), D_min/D_max = 0.45 (paper), or 50:50 with ratio 1.4")
    p.add_argument("--species", type=arg_int(0), default=64, help="M diameter species (0: continuous)")
    p.add_argument("--checkpoint-every", type=arg_int(1), default=5000,
                   help="sweeps between checkpoints (default 5000)")
    p.add_argument("--checkpoint-seconds", type=arg_range(0, lo_open=True), default=120.0,
                   help="also checkpoint once this many seconds passed since the last one (default 120)")
    p.add_argument("--min-tau", type=arg_range(0, lo_open=True), default=None,
                   help="run a chain in chunks (the first --sweeps long) until its rule passes it with >= this many "
                        "tau_alpha after Z settled (granshear.swapmc.equilibrate_until; default: one fixed-length run)")
    p.add_argument("--rule", choices=("settled-v2", "settled-eos-v1"), default=None,
                   help="with --min-tau: the equilibration rule (default settled-v2; settled-eos-v1 also holds Z to the "
                        "bracketed equilibrium Z tabulated for (N, d, phi_g, swap window), docs/swapmc.md)")
    p.add_argument("--max-sweeps", type=arg_int(1), default=None,
                   help="with --min-tau: the chain's budget of sweeps (default 8 x --sweeps, the pipeline's; raise it to continue a "
                        "refused chain)")
    p.add_argument("--out", default="runs/prepare.h5", help="HDF5 store (created if missing, never truncated)")
    p.add_argument("--name", default=None, help="run/packing name (default phig<phi>_n<N>_d<d>_s<seed>)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue an interrupted run of that name (the default; kept for old scripts)")
    again.add_argument("--no-resume", action="store_true", help="refuse to continue an existing run")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run/packing of that name")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_prepare)
