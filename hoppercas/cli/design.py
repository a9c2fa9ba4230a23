"""design and massflow: the designer's check in physical units, and Jenike's mass-flow limit."""

from __future__ import annotations

from hoppercas.cli.errors import EXIT_OK, exit_code
from hoppercas.cli.output import folder_of, make_folders, print_json

__all__ = ["run_design", "run_massflow"]


def _design_inputs(args):
    """The design from the file (if any) with the flags' values on top; validated once."""
    import copy

    from hoppercas.model.si import ALTERNATIVES, FIELDS, design_from_dict, read_design_file

    data = copy.deepcopy(read_design_file(args.file)) if args.file is not None else {}
    given = {(s, n): getattr(args, f"design_{s}_{n}") for s, n, _, _, _ in FIELDS
             if getattr(args, f"design_{s}_{n}") is not None}
    if args.file is None:
        if not given:
            raise ValueError("give a TOML design file or the design's flags (see hoppercas design --help)")
        for section, _, _, _, _ in FIELDS:  # so that a missing value is named by its flag
            data.setdefault(section, {})
    for (section, name), value in given.items():
        part = data.setdefault(section, {})
        if not isinstance(part, dict):
            break  # design_from_dict names the malformed section
        part[name] = value
        other = ALTERNATIVES.get((section, name))
        if other is not None and (section, other) not in given:
            part.pop(other, None)  # a flag replaces the file's alternative option (both flags: rejected)
    return design_from_dict(data, source=args.file or "command line")


def run_design(args) -> int:
    """``hoppercas design``: the designer's check in physical units; a summary or JSON, and --out's files."""
    from hoppercas.report import output_paths, write_outputs
    from hoppercas.tasks.design_check import check_design

    design = _design_inputs(args)
    if args.out:
        from hoppercas.files import check_output_directory

        check_output_directory(args.out, "--out")
        make_folders(args.out)
    paths = output_paths(args.out) if args.out else None  # checked before any work starts
    check = check_design(design, method=args.method)
    written = write_outputs(check, paths) if paths else None
    if args.json:
        out = check.as_dict()
        if written:
            out["files"] = written["paths"]
            out["drawing_dimensions"] = written["dimensions"]
        print_json(out, check, answered=check.sizing)  # answered_by and attempts: the insert sizing's
    else:
        _print_design(check)
        for path in (written["paths"].values() if written else ()):
            print(f"wrote {path}")
    return exit_code(check)


def _print_design(check):
    """The design check as text: verdicts, the insert in millimetres, the wall stresses, the warnings."""
    from hoppercas.report import dimensions, mm

    m, h = check.design.material, check.design.hopper
    print(f"hoppercas design: delta = {m.delta:g} deg, wall friction = {m.wall_friction:g} deg, density = "
          f"{m.density:g} kg/m3, half angle = {h.half_angle:g} deg, outlet {mm(h.outlet_diameter)}, "
          f"height {mm(h.height)}")
    print(f"mass flow: {check.mass_flow.verdict}")
    print(f"status {check.status}: {check.message}")
    if check.insert is not None:
        order = "with" if check.recommended_order == 1 else "without"
        print(f"insert ({order} correction): " + ", ".join(f"{k} = {mm(v)}" for k, v in dimensions(check).items()
                                                          if k not in ("D_out", "D_top", "H")))
        other = check.inserts.get(1 - check.recommended_order)
        if other is not None:
            print(f"  {'without' if check.recommended_order == 1 else 'with'} correction: 2R = "
                  f"{mm(other.base_diameter)}, W = {mm(other.gap)}, h_edge = {mm(other.bottom_height)}")
        print(f"  a = {mm(check.problem.a)}, O at {mm(check.problem.o_height)} above the outlet")
    err = "not available" if check.expansion_error is None else f"{check.expansion_error:.3g}"
    print(f"expansion-error estimate of W/R: {err}")
    if check.stagnant is not None:
        print(f"stagnant zone: {check.stagnant.message}")
    if check.wall_stresses:
        print(f"{'wall':>8s}{'height':>12s}{'r/a':>8s}{'normal kPa':>12s}{'shear kPa':>12s}")
        for w in check.wall_stresses:
            print(f"{w.wall:>8s}{mm(w.height_m):>12s}{w.r_over_a:8.3f}{w.normal_kPa:12.4g}{w.shear_kPa:12.4g}")
    for w in check.warnings:
        print(f"warning: {w}")


def run_massflow(args) -> int:
    """``hoppercas massflow``: Jenike's mass-flow limit theta_max of a bare cone, a verdict, or the chart."""
    from hoppercas.tasks.massflow import mass_flow_limit

    if args.chart:
        if args.delta is not None or args.wall_friction is not None or args.mu is not None:
            raise ValueError("--chart draws the whole chart: give it without --delta, --wall-friction, --mu")
        from hoppercas import plotting
        from hoppercas.files import atomic_path, check_output_path

        check_output_path(args.chart, (".png",), "--chart")
        make_folders(folder_of(args.chart))
        with atomic_path(args.chart) as tmp:  # a reader never sees a half-written chart
            plotting.plot_mass_flow_chart(tmp, method=args.method)
        print(f"wrote {args.chart}")
        return EXIT_OK
    if args.delta is None:
        raise ValueError("--delta is required (or --chart)")
    result = mass_flow_limit(args.delta, args.wall_friction, mu=args.mu, method=args.method,
                             half_angle=args.half_angle)
    if args.json:
        print_json(result.as_dict(), result)
    else:
        print(f"hoppercas massflow: delta = {result.delta:g} deg, wall friction = {result.wall_friction:g} deg")
        print(f"answered by {result.answered_by or 'none'}; status {int(result.status)} ({result.status.name}): "
              f"{result.message}")
        if result.success:
            closed = "undefined" if result.closed_form_deg is None else f"{result.closed_form_deg:.6f} deg"
            print(f"theta_max = {result.theta_max_deg:.6f} deg ({result.limit}); closed form theta_c = {closed}")
            if result.mass_flow is not None:
                print(f"half angle {result.half_angle:g} deg: {'mass flow' if result.mass_flow else 'no mass flow'} "
                      f"(radial stress field {'exists' if result.mass_flow else 'does not exist'})")
    return exit_code(result)
