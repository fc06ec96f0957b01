"""Sampling: every sampled quantity of a campaign, drawn up front.

Plain random sampling gives each parameter its own stream ``default_rng([seed,
crc32(name)])`` drawing one vector of ``n_samples`` values, in the fixed order of
:data:`~experiments.campaign.spec.PARAMS`: the first ``k`` samples of a campaign are the
samples of the same campaign run with ``runs = k`` (raising ``--runs`` extends, never
reshuffles). ``sampling = "latin" | "sobol"``: Latin hypercube or scrambled Sobol points
(``scipy.stats.qmc``) through each distribution's inverse CDF. The noise seed of sample ``i``
is ``SeedSequence([seed, NOISE_STREAM, i])``.
"""

from __future__ import annotations

import zlib

import numpy as np

from experiments.campaign.spec import NOISE_UNITS, PARAMS, PER_WHEEL, WHEELS, Campaign, Dist

NOISE_STREAM = 0x6E6F6973  # "nois": the noise-seed stream of SeedSequence([seed, NOISE_STREAM, i])


def _stream(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def noise_seed(seed: int, sample: int) -> int:
    """The noise seed of sample ``sample`` (the same for every maneuver, controller, solver)."""
    return int(np.random.SeedSequence([seed, NOISE_STREAM, sample]).generate_state(1)[0])


def sample_parameters(c: Campaign) -> dict[str, np.ndarray]:
    """Every sampled quantity, ``n_samples`` values each, in the fixed order of :data:`PARAMS`
    then the noise keys. Keys: ``section.key`` (``friction.mu_scale_<w>``,
    ``friction.tire_bx_scale_<w>``, ``friction.tire_by_scale_<w>`` per wheel) and
    ``noise.<prefix>_<std|bias>_<unit>`` (TOML units)."""
    n = c.samples
    if c.sampling != "random":
        return _sample_qmc(c)
    out: dict[str, np.ndarray] = {}
    for sec, key, _lo, _hi in PARAMS:
        name = f"{sec}.{key}"
        d = c.dists.get(name)
        if d is None:
            continue
        if key in PER_WHEEL:
            for w in WHEELS:
                out[f"{name}_{w}"] = d.sample(_stream(c.seed, f"{name}_{w}"), n)
        else:
            out[name] = d.sample(_stream(c.seed, name), n)
    for prefix, what, d in c.noise:
        name = f"noise.{prefix}_{what}_{NOISE_UNITS[prefix][1]}"
        out[name] = d.sample(_stream(c.seed, name), n)
    return out


def _quantities(c: Campaign) -> list[tuple[str, Dist]]:
    """Every sampled quantity in the fixed order of :func:`sample_parameters`."""
    out: list[tuple[str, Dist]] = []
    for sec, key, _lo, _hi in PARAMS:
        name = f"{sec}.{key}"
        d = c.dists.get(name)
        if d is None:
            continue
        out += [(f"{name}_{w}", d) for w in WHEELS] if key in PER_WHEEL else [(name, d)]
    out += [(f"noise.{p}_{w}_{NOISE_UNITS[p][1]}", d) for p, w, d in c.noise]
    return out


def _sample_qmc(c: Campaign) -> dict[str, np.ndarray]:
    """Latin hypercube or scrambled Sobol points (``scipy.stats.qmc``, seeded by the
    campaign seed) over the quantities that vary, each mapped through its inverse CDF. Unlike
    plain random sampling, the points depend on the run count (a larger campaign is not a
    prefix-extension of a smaller one); Sobol balances best at a power of two."""
    import warnings

    from scipy.stats import qmc

    qs = _quantities(c)
    vary = [(k, d) for k, d in qs if d.varies]
    rng = np.random.default_rng([c.seed, zlib.crc32(b"qmc")])
    out: dict[str, np.ndarray] = {k: d.ppf(np.full(c.samples, 0.5)) for k, d in qs if not d.varies}
    if vary:
        eng = (qmc.LatinHypercube(d=len(vary), seed=rng) if c.sampling == "latin"
               else qmc.Sobol(d=len(vary), scramble=True, seed=rng))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Sobol's balance warning off powers of two
            pts = eng.random(c.samples)
        pts = np.clip(pts, 0.0, np.nextafter(1.0, 0.0))
        for j, (k, d) in enumerate(vary):
            out[k] = d.ppf(pts[:, j])
    return {k: out[k] for k, _ in qs}
