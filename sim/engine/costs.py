"""The cost J = ½ x(tf)ᵀ S_f x(tf) + ½ ∫ (xᵀ Q x + uᵀ R u) dt of a run: the one place it is
assembled (the running integrals come from the truth, integrated with its own steps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CostTerms:
    """The three parts of J (the plant's cost units)."""

    terminal: float
    state: float
    control: float

    @property
    def total(self) -> float:
        return self.terminal + self.state + self.control

    def as_dict(self) -> dict[str, float]:
        """``{"terminal", "state", "control"}`` (the summaries' ``cost_terms``)."""
        return {"terminal": self.terminal, "state": self.state, "control": self.control}


def terminal_cost(s_f: np.ndarray, x_f: np.ndarray) -> float:
    """½ x_fᵀ S_f x_f."""
    return 0.5 * float(x_f @ s_f @ x_f)


def cost_terms_of(truth, s_f: np.ndarray) -> CostTerms:
    """J's parts of a truth at the end of its run (terminal on its flight-model end state)."""
    return CostTerms(terminal_cost(s_f, np.asarray(truth.terminal_state())),
                     float(truth.state_cost), float(truth.control_cost))
