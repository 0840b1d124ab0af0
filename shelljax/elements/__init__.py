"""Element types: each module has a pure energy on a local stencil and a builder of
its stencil arrays. Energies are ``energy(x_local, params) -> scalar``; gradients and
Hessians come from JAX (see :mod:`shelljax.assembly`)."""

from . import contact, gravity, hinge, load, membrane, midedge, pin, spring

__all__ = ["contact", "gravity", "hinge", "load", "membrane", "midedge", "pin", "spring"]
