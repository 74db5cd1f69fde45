"""What an object's class declares it can do, for the choice between a compiled and a readable path.

(Which optional parts a plant has is the protocols it declares: :mod:`fsw.plant`.)

* **Whether a compiled twin still serves** (:class:`Mirrors`): a compiled twin is written for
  the Python methods of one class, and declares which (``Mirrors(owner, names, what)``). A
  subclass that redefines one of them would be flown by a twin of another model, so the twin is
  refused, and the refusal says why (:meth:`Mirrors.why_not`): the reason is reported with the
  path that runs (``FlightExecutive.tick_reason``; a run's ``paths.tick_reason``), never taken
  silently.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mirrors:
    """A compiled twin's declaration: it computes what ``owner``'s methods ``names`` compute,
    for objects whose class has those very methods. ``what`` names the twin in a refusal."""

    owner: type
    names: tuple[str, ...]
    what: str

    def why_not(self, obj: object) -> str | None:
        """None when the twin serves ``obj``; else which method of its class departs."""
        cls = type(obj)
        for name in self.names:
            if getattr(cls, name, None) is not getattr(self.owner, name):
                return (f"{cls.__name__}.{name} is not {self.owner.__name__}.{name}, which "
                        f"{self.what} mirrors")
        return None
