"""Periodic frames: coarse graining with periodic images equals the explicitly tiled system,
voxel by voxel (plain periodic boxes, a Lees–Edwards box, a box periodic in x only), a
periodic lattice is uniform up to its faces, and bad periodic inputs are refused."""
import itertools

import numba
import numpy as np
import pytest

import cg
from cg.blocks import coarse_grain_blocks, subframe
from cg.fields import coarse_grain
from cg.kernel import Gaussian, Heaviside, Lucy
from cg.periodic import unfold

LO = np.array([-1.2, 0.3, 2.0])
SPAN = np.array([3.0, 2.7, 2.4])
TOL = 1e-10          # max |periodic − tiled| / max |tiled| per field


def lattice_vectors(periodic, le):
    """Rows a_k: L_k e_k on periodic axes, a_g = L_g e_g + δ e_f in a Lees–Edwards box."""
    A = np.diag(np.where(periodic, SPAN, 0.0))
    if le is not None:
        A[le[1], le[0]] = le[2]
    return A


def wrap(X, periodic, le):
    """Points moved into the box by lattice vectors, the gradient axis first."""
    A = lattice_vectors(periodic, le)
    X = X.copy()
    order = [0, 1, 2] if le is None else [le[1]] + [a for a in range(3) if a != le[1]]
    for a in order:
        if periodic[a]:
            k = np.floor((X[:, a] - LO[a]) / SPAN[a])
            X -= k[:, None] * A[a]
    return X


def system(seed=0, periodic=(True, True, True), le=None, le_ref=None, n=70, cut=0.7,
           given_branch=False):
    """A random periodic system: reference positions in the box, displacements U (some carry
    particles across a face; the current positions are wrapped back), pair contacts between
    particles closer than ``cut`` through any face, wall contacts with points wrapped into
    the box.  Returns the frame, its reference, and what tiling needs."""
    rng = np.random.default_rng(seed)
    periodic = tuple(periodic)
    A = lattice_vectors(periodic, le)
    X0 = LO + rng.uniform(0, 1, (n, 3)) * SPAN
    U = rng.normal(0, 0.15, (n, 3))
    X = wrap(X0 + U, periodic, le)
    V = rng.normal(0, 1, (n, 3))
    m = rng.uniform(1, 2, n)
    r = rng.uniform(0.1, 0.25, n)
    # pairs: the shortest branch over the neighbouring images, by brute force
    shifts = np.array([s for s in itertools.product((-1, 0, 1), repeat=3)
                       if all(p or v == 0 for p, v in zip(periodic, s))], float) @ A
    pi, pj, br = [], [], []
    for a in range(n):
        for b in range(a + 1, n):
            d = X[a] - X[b] - shifts
            k = np.argmin(np.einsum("ij,ij->i", d, d))
            if np.linalg.norm(d[k]) < cut:
                i, j, l = (a, b, d[k]) if rng.random() < 0.5 else (b, a, -d[k])
                pi.append(i); pj.append(j); br.append(l)
    pi, pj, br = np.array(pi), np.array(pj), np.array(br)
    f = rng.normal(0, 1, br.shape) - 2.0 * br
    wp = rng.choice(n, 10, replace=False)
    w = rng.normal(0, 0.15, (10, 3))
    wpt = wrap(X[wp] - w, periodic, le)
    wf = rng.normal(0, 1, (10, 3))
    box = np.stack([LO, LO + SPAN], axis=1)
    fr = cg.Frame(positions=X, velocities=V, radii=r, masses=m, ids=np.arange(n) + 100,
                  pair_i=pi, pair_j=pj, pair_force=f, pair_branch=br if given_branch else None,
                  wall_particle=wp, wall_point=wpt, wall_force=wf, box=box, periodic=periodic,
                  lees_edwards=le, source="periodic system")
    ref = cg.Frame(positions=X0, velocities=np.zeros_like(X0), radii=r, masses=m,
                   ids=np.arange(n) + 100, box=box, periodic=periodic, lees_edwards=le_ref,
                   source="reference")
    crossing = np.abs(br - (X[pi] - X[pj])).max(axis=1) > 1e-9
    return fr, ref, dict(U=U, branch=br, wall_branch=w, crossing=crossing, A=A, le=le,
                         le_ref=le_ref)


def tiled(fr, info, k=1):
    """The same system tiled (2k + 1)³ (2k + 1 along each periodic axis) as real particles and
    real contact segments in a non-periodic frame, with the true image displacements."""
    A, le, le_ref = info["A"], info["le"], info["le_ref"]
    n = fr.n_particles
    tiles = list(itertools.product(*[range(-k, k + 1) if p else (0,) for p in fr.periodic]))
    X, V, U, pi, pj, br, f, wp, wpt, wf = ([] for _ in range(10))
    for t, tv in enumerate(tiles):
        tv = np.array(tv, float)
        Xt = fr.positions + tv @ A
        Vt = fr.velocities.copy()
        Ut = info["U"].copy()
        if le is not None:
            Vt[:, le[0]] += tv[le[1]] * le[3]
            Ut[:, le[0]] += tv[le[1]] * (le[2] - (le_ref[2] if le_ref else 0.0))
        X.append(Xt); V.append(Vt); U.append(Ut)
        pi.append(fr.pair_i + t * n); pj.append(fr.pair_j + t * n)
        br.append(info["branch"]); f.append(fr.pair_force)
        wp.append(fr.wall_particle + t * n); wf.append(fr.wall_force)
        wpt.append(Xt[fr.wall_particle] - info["wall_branch"])
    X, V, U = np.concatenate(X), np.concatenate(V), np.concatenate(U)
    k = len(tiles)
    m, r = np.tile(fr.masses, k), np.tile(fr.radii, k)
    big = cg.Frame(positions=X, velocities=V, radii=r, masses=m, pair_i=np.concatenate(pi),
                   pair_j=np.concatenate(pj), pair_force=np.concatenate(f),
                   pair_branch=np.concatenate(br), wall_particle=np.concatenate(wp),
                   wall_point=np.concatenate(wpt), wall_force=np.concatenate(wf), source="tiled")
    ref = cg.Frame(positions=X - U, velocities=np.zeros_like(X), radii=r, masses=m, source="tiled ref")
    return big, ref


def box_grid(h=0.15):
    n = np.round(SPAN / h).astype(int)
    return cg.Grid(LO, SPAN / n, n)


def wide_grid(periodic=(True, True, True), ext=0.4, h=0.17, cut=1.1):
    """A grid beyond the box: by ``ext`` on periodic axes, by the cutoff on the others."""
    e = np.where(periodic, ext, cut)
    lo = LO - e - 0.013
    n = np.ceil((SPAN + 2 * e) / h).astype(int)
    return cg.Grid(lo, h, n)


def max_rel_diff(a, b):
    """{field: max |a − b| / max |b|} over the voxels (NaN masks must agree)."""
    out = {}
    for name in b:
        assert np.array_equal(np.isnan(a[name]), np.isnan(b[name])), name
        scale = np.nanmax(np.abs(b[name])) or 1.0
        out[name] = float(np.nanmax(np.abs(a[name] - b[name])) / scale)
    return out


def check_tiled(fr, ref, info, grid, kernel, k=1):
    big, bigref = tiled(fr, info, k)
    use_ref = kernel.has_gradient
    a = coarse_grain(fr, grid, kernel, reference=ref if use_ref else None)
    b = coarse_grain(big, grid, kernel, reference=bigref if use_ref else None)
    assert set(a) == set(b)
    assert (a["density"] > 0).mean() > 0.5
    d = max_rel_diff(a, b)
    assert max(d.values()) < TOL, d
    return a, d


# --- the tiled comparisons -------------------------------------------------------------
@pytest.mark.parametrize("kernel", [Gaussian(0.3), Lucy(0.3), Heaviside(0.45)], ids=lambda k: k.name)
@pytest.mark.parametrize("which", ["box", "wide"])
def test_periodic_equals_tiled(kernel, which):
    fr, ref, info = system(seed=1)
    assert info["crossing"].sum() >= 10            # pairs whose short branch crosses a face
    assert fr.pair_branch is None                  # coarse_grain finds the minimum image
    g = box_grid() if which == "box" else wide_grid()
    a, _ = check_tiled(fr, ref, info, g, kernel)
    assert a.meta["periodic"] == [True, True, True]
    assert a.meta["periodic_images"]["particles"] > fr.n_particles
    assert a.meta["n_particles"] == fr.n_particles


@pytest.mark.parametrize("which", ["box", "wide"])
def test_lees_edwards_equals_tiled_sheared_copy(which):
    le = (0, 2, 0.37 * SPAN[0], 0.8)          # flow x, gradient z
    fr, ref, info = system(seed=2, le=le, le_ref=(0, 2, 0.1 * SPAN[0], 0.0), given_branch=True)
    assert fr.lees_edwards == le
    assert info["crossing"].sum() >= 10
    # a particle that crossed the gradient face was shifted by the offset: the minimum image
    # of a Lees–Edwards box gives back its displacement
    assert np.abs(fr.displacements(ref) - info["U"]).max() < 1e-12
    g = box_grid() if which == "box" else wide_grid()
    check_tiled(fr, ref, info, g, Gaussian(0.3))
    # the minimum-image branch of the sheared box equals the brute-force shortest one
    frb = cg.Frame(**{**vars(fr), "pair_branch": None})
    assert np.abs(frb.minimum_image(fr.positions[fr.pair_i] - fr.positions[fr.pair_j])
                  - info["branch"]).max() < 1e-12


def test_periodic_in_x_only_equals_tiled():
    per = (True, False, False)
    fr, ref, info = system(seed=3, periodic=per)
    assert info["crossing"].sum() >= 3
    check_tiled(fr, ref, info, wide_grid(per), Gaussian(0.3))
    check_tiled(fr, ref, info, wide_grid(per, ext=0.0, h=SPAN[0] / 20), Gaussian(0.3))  # x: in the box


def test_kernel_wider_than_the_box_equals_tiled():
    # cutoff 2.7 > the box spans (3.0, 2.7, 2.4): images two boxes away reach the grid
    le = (1, 0, 0.3 * SPAN[1], 0.4)
    fr, ref, info = system(seed=7, le=le)
    a, _ = check_tiled(fr, ref, info, box_grid(0.45), Gaussian(0.9), k=2)
    assert a.meta["periodic_images"]["particles"] > 27 * fr.n_particles


# --- a uniform lattice is uniform up to its faces ------------------------------------------
def sc_lattice(n=6, a=1.0, periodic=True):
    g = (np.arange(n) + 0.5) * a
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    idx = np.arange(n ** 3).reshape(n, n, n)
    pi, pj = [], []
    for ax in range(3):                      # +ax neighbours, through the faces
        pi.append(idx.ravel()); pj.append(np.roll(idx, -1, axis=ax).ravel())
    pi, pj = np.concatenate(pi), np.concatenate(pj)
    l = -a * np.repeat(np.eye(3), n ** 3, axis=0)     # X_i − X_j through the faces: −a e
    f = 2.0 * l / a                                   # repulsive: pushes i away from j
    return cg.Frame(positions=X, velocities=np.zeros_like(X), radii=np.full(len(X), 0.5),
                    masses=np.ones(len(X)), pair_i=pi, pair_j=pj, pair_force=f,
                    box=[[0, n * a]] * 3, periodic=(periodic,) * 3), -np.einsum("ki,kj->ij", f, l)


def test_uniform_periodic_lattice_is_uniform_at_the_faces():
    n, a = 6, 1.0
    fr, lw = sc_lattice(n, a)
    k = Gaussian(0.75)
    g = cg.Grid([0, 0, 0], a / 4, (4 * n,) * 3)
    res = coarse_grain(fr, g, k, fields=["density", "contact_stress"])
    rho, s = res["density"], res["contact_stress"]
    # the fields repeat with the lattice period, faces included (voxels 0-3 = voxels 8-11)
    for q in (rho, s):
        for ax in range(3):
            face = np.take(q, range(0, 4), axis=ax)
            inner = np.take(q, range(8, 12), axis=ax)
            assert np.abs(face - inner).max() <= 1e-12 * np.abs(q).max()
    bulk = n ** 3 / (n * a) ** 3
    assert np.ptp(rho) / bulk < 0.01                       # the 3R lattice-sum ripple
    assert abs(rho.mean() / bulk - 1) < 3e-3                # quadrature at h = R/3
    # the cell average of the contact stress is the Love–Weber sum over the volume
    vol = (n * a) ** 3
    assert np.abs(s.mean(axis=(0, 1, 2)) - lw / vol).max() < 1e-3 * np.abs(lw).max() / vol
    assert s[..., 0, 0].max() < 0 and np.allclose(s[..., 0, 0], s[..., 1, 1].transpose(1, 0, 2))
    # without images the face voxels miss a third or more of their neighbourhood
    fr_open, _ = sc_lattice(n, a, periodic=False)
    fr_open = cg.Frame(**{**vars(fr_open), "pair_branch": fr.minimum_image(fr.branches())})
    rho_open = coarse_grain(fr_open, g, k, fields=["density"])["density"]
    assert rho_open[0, 2 * n, 2 * n] / bulk < 0.7
    assert np.ptp(rho_open) / bulk > 0.5


# --- blocks, threads, refusals -------------------------------------------------------------
def test_blocks_and_threads_equal_single_grid():
    le = (1, 0, 0.2 * SPAN[1], -0.5)          # flow y, gradient x
    fr, ref, info = system(seed=4, le=le)
    g, k = wide_grid(), Gaussian(0.3)
    a = coarse_grain(fr, g, k, reference=ref)
    b = coarse_grain_blocks(fr, g, k, reference=ref, block=(7, 5, 6))
    assert b.meta["periodic_images"] == a.meta["periodic_images"]
    assert b.meta["n_particles"] == fr.n_particles
    assert max(max_rel_diff(b, a).values()) < 1e-13
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        c = coarse_grain(fr, g, k, reference=ref)
    finally:
        numba.set_num_threads(threads)
    for name in a:
        assert np.array_equal(a[name], c[name], equal_nan=True), name
    with pytest.raises(ValueError, match="unfold"):
        subframe(fr, g.bounds, k.cutoff)


def test_unfold_keeps_contact_ends():
    fr, ref, info = system(seed=5)
    img, iref = unfold(fr, box_grid().bounds, 0.9, ref)
    assert not any(img.periodic) and img.n_contacts > fr.n_contacts
    # every contact image joins the images of its two particles along the short branch
    np.testing.assert_allclose(img.positions[img.pair_i] - img.positions[img.pair_j],
                               img.pair_branch, atol=1e-12)
    assert np.linalg.norm(img.pair_branch, axis=1).max() < 0.7
    # and every wall-contact image its particle's image and the nearest image of the point
    lw = img.positions[img.wall_particle] - img.wall_point
    gap = np.abs(lw[:, None, :] - info["wall_branch"][None]).max(axis=2).min(axis=1)
    assert img.n_wall_contacts > fr.n_wall_contacts and gap.max() < 1e-12
    # the reference positions are X − U, U the displacement of the image's parent
    U = img.displacements(iref)
    gap = np.abs(U[:, None, :] - info["U"][None]).max(axis=2).min(axis=1)
    assert gap.max() < 1e-12


def test_periodic_refusals():
    fr, ref, _ = system(seed=6, n=20)
    kw = vars(fr)
    g, k = box_grid(), Gaussian(0.3)
    with pytest.raises(cg.FrameError, match="no box"):
        coarse_grain(cg.Frame(**{**kw, "box": None}), g, k)
    with pytest.raises(cg.FrameError, match="periodic axis y has box span"):
        coarse_grain(cg.Frame(**{**kw, "box": [[0, 1], [2, 2], [0, 1]]}), g, k)
    bad = [((0, 2, 0.1), "flow_axis, gradient_axis, offset, velocity"),
           ((0, 0, 0.1, 0.0), "both x"),
           ((3, 0, 0.1, 0.0), "flow_axis must be 0, 1 or 2"),
           ((0, 1.0, 0.1, 0.0), "gradient_axis must be"),
           ((0, 2, float("nan"), 0.0), "finite"),
           ((0, 2, "a", 0.0), "numbers")]
    for le, msg in bad:
        with pytest.raises(cg.FrameError, match=msg):
            cg.Frame(**{**kw, "lees_edwards": le})
    with pytest.raises(cg.FrameError, match="needs a box"):
        cg.Frame(**{**kw, "box": None, "lees_edwards": (0, 2, 0.1, 0.0)})
    with pytest.raises(cg.FrameError, match="periodic flow and gradient"):
        cg.Frame(**{**kw, "periodic": (True, True, False), "lees_edwards": (0, 2, 0.1, 0.0)})
    fle = cg.Frame(**{**kw, "lees_edwards": (0, 2, 0.1, 0.0)})
    rle = cg.Frame(**{**vars(ref), "lees_edwards": (1, 2, 0.1, 0.0)})
    with pytest.raises(cg.FrameError, match="differ from those of the reference"):
        coarse_grain(fle, g, k, reference=rle)
    with pytest.raises(cg.FrameError, match="periodic images along"):
        coarse_grain(cg.Frame(**{**kw, "box": np.stack([LO, LO + 1e-7], axis=1)}), g, k,
                     fields=["density"])
