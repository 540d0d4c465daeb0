"""The colours the SoG colour kernel compares: RGB as given, or shading-invariant.

The colour kernel ``exp(-|c_i - c_j|^2 / (2 sigma_c^2))`` of E_t compares an image
Gaussian's mean colour with an object Gaussian's colour. The asset's colour of a surface
point is one value, but the image shows it brighter or darker as the surface turns towards or
away from the light: Lambertian shading scales a colour, and a hand-held object turns all the
time. In RGB a surface that faces away from the light matches darker parts of the asset better
than its own, so at the true pose E_t is not at its maximum and pulls the object's rotation
away from it (docs/OBJECTIVE.md, "The colour kernel compares chromaticity"). Chromaticity,
the colour divided by its brightness, is unchanged by that scaling and keeps hue and
saturation, which is what tells the faces of a printed box apart.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

__all__ = ["COLOUR_SPACES", "CHROMATICITY_FLOOR", "colour_features"]

#: Colour spaces ``sog.colour_space`` accepts.
COLOUR_SPACES = ("rgb", "chromaticity")

#: Brightness (sum of the three channels, RGB in [0, 1]) added below the division: a
#: near-black colour has no reliable hue (its few counts are mostly noise), so it maps towards
#: 0 instead of to a random chromaticity, and black stays apart from white.
CHROMATICITY_FLOOR = 0.1


def colour_features(
    colors: Float[np.ndarray, "... 3"], space: str = "rgb"
) -> Float[np.ndarray, "... 3"]:
    """The colours as the kernel compares them, on the host (the colours are constants).

    ``"rgb"``: unchanged (the paper). ``"chromaticity"``: ``c / (c_r + c_g + c_b + floor)``,
    invariant to a common factor on the three channels for every colour well above the floor.
    Both sides of E_t (image and object Gaussians) must go through the same map.
    """
    c = np.asarray(colors)
    if space == "rgb":
        return c
    if space == "chromaticity":
        brightness = np.sum(c, axis=-1, keepdims=True)
        return (c / (brightness + CHROMATICITY_FLOOR)).astype(c.dtype)
    raise ValueError(f"colour space {space!r}: expected one of {COLOUR_SPACES}")
