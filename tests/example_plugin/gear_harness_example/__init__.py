"""An example gear-harness plugin: the explicit midpoint rule and an exponential-decay problem.

It is what the README shows a plugin author: subclass a harness base class, make an instance, and
name it in an entry point of the group ``gear_harness.methods`` or ``gear_harness.problems``.
(The entry point ``example-broken`` names a module that does not exist, to show how a broken
plugin is listed as unavailable without breaking the others.)
"""

import numpy as np

from gear_harness import Capabilities, ExactReference, Parameter, Problem, ProblemFactory
from gear_harness.methods.fixed_step import FixedStepMethod


class Midpoint(FixedStepMethod):
    """The explicit midpoint rule, y_{k+1} = y_k + h f(t_k + h/2, y_k + h/2 f_k); order 2."""

    name = "example-midpoint"
    capabilities = Capabilities(fixed_step=True, order=2, events=True)
    description = "explicit midpoint rule (example plugin)"
    citation = "Hairer, Nørsett & Wanner, Solving ODEs I, sec. II.1"

    def advance(self, problem, t, y, fy, h):
        return y + h * problem.rhs(t + 0.5 * h, y + 0.5 * h * fy)


def _decay(rate):
    return Problem(
        name="example-decay",
        rhs=lambda t, y: -rate * y,
        jac=lambda t, y: np.array([[-rate]]),
        y0=np.array([1.0]),
        t_span=(0.0, 1.0),
        reference=ExactReference(lambda t: np.exp(-rate * np.asarray(t))[:, None], 1.0, "y = exp(-rate t)"),
        description="exponential decay y' = -rate y (example plugin)",
        citation="Dahlquist (1963)",
        tags={"nonstiff", "exact-reference"},
        params={"rate": rate},
    )


midpoint = Midpoint()
decay = ProblemFactory("example-decay", _decay, (Parameter("rate", 2.0, float, "decay rate"),),
                       summary="exponential decay (example plugin)")
