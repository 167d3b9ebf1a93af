"""The array types of the learner's annotations: ``Array`` where a function is traced by jax
(it receives jax arrays, or numpy arrays that jit converts), ``ArrayLike`` where a numpy-facing
function accepts anything ``np.asarray`` takes."""

from __future__ import annotations

from typing import TypeAlias

import jax
import numpy.typing as npt

Array: TypeAlias = jax.Array
ArrayLike: TypeAlias = npt.ArrayLike
Params: TypeAlias = dict[str, Array]  # a policy's parameters, by name
