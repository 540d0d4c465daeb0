"""SoG alignment energy E_t of one frame (paper eq. 3-5 and supplementary 10.4-10.5).

    E_t = sum_i min( sum_j v_j E_ij , E_ii ),   E_ij = d(c_i, c_j) * overlap(B_i, B_j)

(the formulas of ``_overlap``, written out inline here for speed; the tests check the two agree).

i runs over the valid image Gaussians, j over the object Gaussians among whose neighbour lists
i appears (each object Gaussian considers k image Gaussians). The sum over j is a scatter-add
of the (N, k) pair energies into the M image Gaussians. ``v_j`` is the visibility gate: 1 when
the Gaussian is in front of the camera and the hand mask is 0 at ``round(mu2D_j)`` (positions
outside the image count as unoccluded: the hand mask is 0 there). E_t is in pixel^2 (it
approaches the visible image-SoG area sum_i pi sigma_i^2 at a perfect fit); the optional
normalisation divides by that area.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..geometry import MIN_DEPTH, project_camera_points, projected_radius, transform_points
from ..sog import knn_image_gaussians
from ._neighbours import lookup_neighbours
from ._overlap import ewa_footprint, self_overlap

__all__ = [
    "image_planes",
    "project_object_gaussians",
    "sog_energy",
    "sog_energy_from_planes",
    "sog_neighbours",
]


def project_object_gaussians(
    means_world: Float[ArrayLike, "N 3"],
    std3d: Float[ArrayLike, " N"],
    intrinsics: Float[ArrayLike, "3 3"],
    rotation_wc: Float[ArrayLike, "3 3"],
    translation_wc: Float[ArrayLike, " 3"],
    *,
    anisotropic: bool = False,
):
    """Project posed object Gaussians (world means, world standard deviations s * rho).

    Returns ``(uv [N,2], footprint, z [N], in_front [N])``: footprint is the isotropic
    variance ``(f_bar std / z)^2`` [N], or the packed EWA covariance [N,3] when anisotropic.
    Points behind the camera get a footprint computed at depth 1, finite and masked later.
    """
    cam = transform_points(rotation_wc, translation_wc, means_world)
    uv, z, in_front = project_camera_points(intrinsics, cam, MIN_DEPTH)
    z_safe = jnp.where(in_front, z, 1.0)
    if anisotropic:
        footprint = ewa_footprint(cam, intrinsics[0, 0], intrinsics[1, 1], std3d, z_safe)
    else:
        footprint = projected_radius(intrinsics, std3d, z, in_front) ** 2
    return uv, footprint, z, in_front


def image_planes(
    image_means: Float[ArrayLike, "*T M 2"],
    image_sigmas: Float[ArrayLike, "*T M"],
    image_colors: Float[ArrayLike, "*T M 3"],
    image_valid: Bool[ArrayLike, "*T M"],
) -> Float[Array, "*T 6 M"]:
    """The image SoG as contiguous planes ``(u, v, sigma^2, r, g, b)`` (leading axes kept).

    Invalid (padding) Gaussians get variance 0, so their pair energies and E_ii are exactly 0
    and no per-pair validity lookup is needed. Building the planes once per window, outside
    the per-frame loop, matters on XLA's CPU backend: a gather whose operand is computed in
    the same program gets that computation fused into it and repeated for every gathered
    element.
    """
    means = jnp.asarray(image_means)
    var = jnp.where(jnp.asarray(image_valid, bool), jnp.asarray(image_sigmas) ** 2, 0.0)
    stacked = jnp.concatenate([means, var[..., None], jnp.asarray(image_colors)], axis=-1)
    return jax.lax.stop_gradient(jnp.swapaxes(stacked, -1, -2))


def sog_energy(
    uv: Float[ArrayLike, "N 2"],
    footprint: Float[ArrayLike, "N ..."],
    gate: Bool[ArrayLike, " N"],
    object_colors: Float[ArrayLike, "N 3"],
    image_means: Float[ArrayLike, "M 2"],
    image_sigmas: Float[ArrayLike, " M"],
    image_colors: Float[ArrayLike, "M 3"],
    image_valid: Bool[ArrayLike, " M"],
    sigma_color,
    **options,
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """``(E_t, sum_i E_ii)`` of one frame; E_t is unnormalised (pixel^2).

    With ``neighbour_table`` the neighbour lists come from the table (see ``_neighbours``),
    otherwise from the exact k-NN of the projected centres. ``gate`` is v_j (in front of the
    camera and, with the visibility gate, not covered by the hand mask). ``options`` are the
    keywords of :func:`sog_energy_from_planes`, the form the objective uses.
    """
    planes = image_planes(image_means, image_sigmas, image_colors, image_valid)
    return sog_energy_from_planes(
        uv, footprint, gate, object_colors, planes, sigma_color, **options
    )


def sog_neighbours(
    uv: Float[ArrayLike, "N 2"],
    object_colors: Float[ArrayLike, "N 3"],
    planes: Float[ArrayLike, "6 M"],
    neighbour_table: Int[ArrayLike, "GY GX k"],
    neighbour_cell: int,
) -> tuple[Int[Array, "N k"], Float[Array, "N k"]]:
    """The neighbour lists of projected object Gaussians and their colour distances.

    Returns ``(idx, |c_i - c_j|^2)``, both without gradient: which image Gaussians are
    compared is a discrete choice, and the colours are constants. The objective computes
    them for the whole window before its differentiable per-frame pass, so the colour
    gathers arrive there as data (see ``sog_energy_from_planes``).
    """
    idx = lookup_neighbours(neighbour_table, uv, neighbour_cell)
    return idx, _colour_distances(planes, idx, object_colors)


def _colour_distances(planes, idx, object_colors) -> Array:
    """``|c_i - c_j|^2`` for every listed pair (no gradient), one gather per channel."""
    planes = jax.lax.stop_gradient(jnp.asarray(planes))
    object_colors = jax.lax.stop_gradient(jnp.asarray(object_colors))
    colour_dist = 0.0
    for q in range(3):
        diff = planes[3 + q][idx] - object_colors[:, q : q + 1]
        colour_dist = colour_dist + diff * diff
    return colour_dist


def sog_energy_from_planes(
    uv: Float[ArrayLike, "N 2"],
    footprint: Float[ArrayLike, "N ..."],
    gate: Bool[ArrayLike, " N"],
    object_colors: Float[ArrayLike, "N 3"],
    planes: Float[ArrayLike, "6 M"],
    sigma_color,
    *,
    neighbour_table: Int[ArrayLike, "GY GX k"] | None = None,
    neighbour_cell: int = 8,
    num_neighbours: int = 64,
    anisotropic: bool = False,
    neighbours: tuple[Int[ArrayLike, "N k"], Float[ArrayLike, "N k"]] | None = None,
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """:func:`sog_energy` on the image SoG given as :func:`image_planes`.

    ``neighbours`` are precomputed :func:`sog_neighbours` (then ``neighbour_table`` is not
    read). On XLA's CPU backend, colour gathers computed in the same program as the pair
    energies are fused into the pair loop and run about three times slower than when they
    arrive as data, which is why the objective precomputes them.
    """
    uv = jnp.asarray(uv)
    gate = jnp.asarray(gate, bool)
    # The image data and colours are constants of the optimisation: only uv and the
    # footprint carry gradients.
    planes = jax.lax.stop_gradient(jnp.asarray(planes))
    if neighbours is not None:
        idx, colour_dist = (jax.lax.stop_gradient(jnp.asarray(a)) for a in neighbours)
    elif neighbour_table is not None:
        idx, colour_dist = sog_neighbours(
            uv, object_colors, planes, neighbour_table, neighbour_cell
        )
    else:
        image_means = planes[:2].T
        idx, found = knn_image_gaussians(uv, image_means, planes[2] > 0, k=num_neighbours)
        gate = gate[:, None] & found
        colour_dist = _colour_distances(planes, idx, object_colors)
    # One gather per plane: on XLA's CPU backend a gather of [M, 6] rows becomes a gather
    # plus transposed copies, several times slower than separate scalar gathers.
    near = tuple(planes[q][idx] for q in range(3))
    sigma_color = jax.lax.stop_gradient(sigma_color)
    colour = colour_dist / (sigma_color * sigma_color)
    ok = gate if gate.ndim == 2 else gate[:, None]
    e_self = self_overlap(planes[2])
    if anisotropic:
        summed = _anisotropic_sums(uv, footprint, near, colour, ok, idx, e_self.shape[0])
        energy = jnp.sum(jnp.minimum(summed, e_self))
    else:
        energy = _isotropic_energy(uv, footprint, near, colour, ok, idx, e_self)
    return energy, jnp.sum(e_self)


def _scatter(pair: Array, idx: Array, m: int) -> Array:
    return jnp.zeros((m,), pair.dtype).at[idx.reshape(-1)].add(pair.reshape(-1))


def _isotropic_pairs(uv, var_j, planes, colour, ok):
    du = planes[0] - uv[:, 0:1]
    dv = planes[1] - uv[:, 1:2]
    var_i = planes[2]
    vj = var_j[:, None]
    var_sum = var_i + vj
    dist2 = du * du + dv * dv
    # d(c_i, c_j) * overlap, the two exponentials merged into one.
    pair = jnp.where(
        ok, 2.0 * jnp.pi * var_i * vj / var_sum * jnp.exp(-0.5 * dist2 / var_sum - colour), 0.0
    )
    return pair, du, dv, dist2, var_sum, vj


@jax.custom_jvp
def _isotropic_energy(uv, var_j, planes, colour, ok, idx, e_self):
    """sum_i min(sum_j E_ij, E_ii) for the isotropic overlap (invalid i have E_ii = 0).

    The custom JVP evaluates the derivative in closed form: with w_ij = [S_i < E_ii] E_ij,
    dE/du_j = sum_i w_ij (mu_i - u_j) / s2, dE/dvar_j = sum_i w_ij (1/var_j - 1/s2 +
    |d|^2 / (2 s2^2)), s2 = var_i + var_j. It is linear in the tangents of uv and var_j, so
    reverse mode transposes it into three fused reductions over the neighbours; generic
    autodiff of the same expression is about 4x slower on CPU. The remaining inputs are
    constants (their tangents are ignored; callers pass them through stop_gradient).
    """
    pair = _isotropic_pairs(uv, var_j, planes, colour, ok)[0]
    return jnp.sum(jnp.minimum(_scatter(pair, idx, e_self.shape[0]), e_self))


@_isotropic_energy.defjvp
def _isotropic_energy_jvp(primals, tangents):
    uv, var_j, planes, colour, ok, idx, e_self = primals
    t_uv, t_var = tangents[0], tangents[1]
    pair, du, dv, dist2, var_sum, vj = _isotropic_pairs(uv, var_j, planes, colour, ok)
    summed = _scatter(pair, idx, e_self.shape[0])
    energy = jnp.sum(jnp.minimum(summed, e_self))
    active = (summed < e_self).astype(pair.dtype)
    w = active[idx] * pair
    inv = 1.0 / var_sum
    c_u = jnp.sum(w * du * inv, axis=-1)
    c_v = jnp.sum(w * dv * inv, axis=-1)
    c_var = jnp.sum(w * (1.0 / vj - inv + 0.5 * dist2 * inv * inv), axis=-1)
    tangent = jnp.sum(c_u * t_uv[:, 0] + c_v * t_uv[:, 1] + c_var * t_var)
    return energy, tangent


def _anisotropic_sums(uv, cov_j, planes, colour, ok, idx, m):
    """sum_j E_ij with the general 2x2 overlap (plain autodiff; the ablation variant)."""
    du = planes[0] - uv[:, 0:1]
    dv = planes[1] - uv[:, 1:2]
    var_i = planes[2]
    a, b, c = (cov_j[:, q : q + 1] for q in range(3))
    sa, sc = a + var_i, c + var_i
    det_sum = sa * sc - b * b
    det_j = jnp.maximum(a * c - b * b, 1e-12)
    maha = (sc * du * du - 2.0 * b * du * dv + sa * dv * dv) / det_sum
    pair = jnp.where(
        ok, 2.0 * jnp.pi * var_i * jnp.sqrt(det_j / det_sum) * jnp.exp(-0.5 * maha - colour), 0.0
    )
    return _scatter(pair, idx, m)
