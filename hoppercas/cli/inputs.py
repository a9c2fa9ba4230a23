"""The material and geometry flags as the library's objects (validated where they are constructed)."""

from __future__ import annotations

from hoppercas.model.parameters import Hopper, Material

__all__ = ["problem_inputs"]


def problem_inputs(args):
    """(Material, Hopper) of the flags ``--delta`` ... ``--a``.

    Raises
    ------
    ValueError
        Naming the parameter and its range (``Hopper`` checks
        :data:`hoppercas.model.parameters.SUPPORTED_RANGES`).
    """
    material = Material(args.delta, wall_friction=args.wall_friction, mu=args.mu,
                        insert_wall_friction=args.insert_wall_friction, insert_mu=args.insert_mu)
    return material, Hopper(args.half_angle, a=args.a)
