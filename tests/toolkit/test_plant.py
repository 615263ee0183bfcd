"""toolkit.plant: a plant whose integration leaves finite values says so in one line, with the
period and the step, instead of the derivative's complaint about a non-finite state."""

import numpy as np
import pytest

from toolkit.dynamics import JointFriction
from toolkit.exceptions import ParameterError
from toolkit.plant import Plant


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_a_plant_that_diverges_names_the_period_and_the_integration(planar, integrator):
    """Before: "x contains NaN or infinite values: [...]" from inside the RK4 stages."""
    plant = Plant(planar, 0.01, friction=JointFriction(viscous=1e308), integrator=integrator)
    plant.reset(np.array([0.1, 0.2, 1.0, -1.0]))
    with pytest.raises(ParameterError, match=r"^the plant's state left finite values in the period from t = 0 s"
                                             rf"{' with RK4 steps of 0.0005 s' if integrator == 'rk4' else ' .*'}: the "
                                             r"motion is unstable or too stiff"):
        for _ in range(5):
            plant.make_step(np.zeros(2))
    calm = Plant(planar, 0.01, friction=JointFriction(viscous=0.1))
    calm.reset(np.array([0.1, 0.2, 1.0, -1.0]))
    assert np.all(np.isfinite(calm.make_step(np.zeros(2))))
