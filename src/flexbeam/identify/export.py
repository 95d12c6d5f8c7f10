"""An identified configuration (TOML) and its campaign spec, from an identification."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

from ..config import parse_config
from ..files import atomic_write
from .result import Identification

__all__ = ["identified_config", "campaign_table", "dump_toml", "write_identified"]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if isinstance(v, int) else repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: dict, comment: str = "") -> str:
    """TOML text of ``data``: a dict of tables of scalars, strings and (nested) lists (what
    a flexbeam config and a campaign spec hold)."""
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    for name, table in data.items():
        lines += ["", f"[{name}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def identified_config(raw_prior: dict, ident: Identification, source: str = "<prior>") -> dict:
    r"""The prior config (a parsed TOML dict) with the identified values in place:

    - ``[stage] mass`` :math:`= k/\widehat{(k/M_b)} - m - \rho L` and ``viscous_friction``
      :math:`= \widehat{(b/M_b)}\,M_b`, with the force constant :math:`k` kept from the prior
      (only the ratios are identifiable; the paper too took :math:`k` from the manual);
    - ``[beam] measured_frequencies``, ``damping_ratios`` (the identified :math:`\omega_i,
      \zeta_i`) and ``frequency_uncertainty`` (each interval's relative half-width: the
      truth's :math:`\omega_i` within :math:`1\pm\delta_i` of the nominal, all of them at
      once with ``CONFIDENCE``, which the certificate and the sampled-loop checks use);
    - ``[simulation] coulomb_friction`` :math:`= \widehat{(F_c/M_b)}\,M_b` and
      ``truth_modes`` at least the identified modes.

    The result is validated by :func:`~flexbeam.config.parse_config`.
    """
    prior = parse_config(raw_prior, source)
    beam = prior.beam
    data = copy.deepcopy(raw_prior)
    k = prior.stage.force_constant
    Mb = k / ident.k_over_mass.value
    data["stage"]["mass"] = Mb - beam.tip_mass - beam.linear_density * beam.length
    data["stage"]["viscous_friction"] = ident.b_over_mass.value * Mb
    data["beam"]["measured_frequencies"] = [e.value for e in ident.omega]
    data["beam"]["damping_ratios"] = [e.value for e in ident.zeta]
    data["beam"]["frequency_uncertainty"] = [e.relative_half_width for e in ident.omega]
    sim = data.setdefault("simulation", {})
    sim["coulomb_friction"] = max(0.0, ident.coulomb_over_mass.value * Mb)
    sim["truth_modes"] = max(int(sim.get("truth_modes", 3)), len(ident.omega))
    parse_config(data, "<identified>")
    return data


def campaign_table(config: dict, ident: Identification) -> dict:
    """The ``[campaign]`` table whose ranges are the intervals: ``frequency_mismatch`` the
    largest relative half-width of the :math:`\\omega_i`, ``coulomb_friction`` the interval
    of :math:`F_c`, ``tip_mass_scale`` the config's ``tip_mass_uncertainty``, disturbance
    level up to d (validated by :func:`~flexbeam.campaign.spec.spec_from_dict`)."""
    from ..campaign.spec import spec_from_dict

    cfg = parse_config(config, "<identified>")
    Mb = cfg.stage.force_constant / ident.k_over_mass.value
    c = ident.coulomb_over_mass
    u = cfg.beam.tip_mass_uncertainty
    table = {"truth_modes": len(ident.omega),
             "frequency_mismatch": max(e.relative_half_width for e in ident.omega),
             "tip_mass_scale": [1.0 - u, 1.0 + u] if u > 0 else [1.0, 1.0],
             "level": [0.0, 1.0],
             "coulomb_friction": [max(0.0, c.low * Mb), max(0.0, c.high * Mb)]}
    spec_from_dict(table, "<identified campaign>")
    return table


def write_identified(ident: Identification, prior_path: str | Path, out: str | Path
                     ) -> tuple[Path, Path]:
    """Write the identified config to ``out`` and its campaign spec beside it
    (``<stem>-campaign.toml``), atomically; returns both paths."""
    prior_path, out = Path(prior_path), Path(out)
    raw = tomllib.loads(prior_path.read_text(encoding="utf-8"))
    data = identified_config(raw, ident, str(prior_path))
    spec = campaign_table(data, ident)
    pct = ", ".join(f"{e.value:.5g}" for e in ident.omega)
    note = (f"Identified by flexbeam identify from {ident.source} (prior {prior_path}).\n"
            f"omega = [{pct}] rad/s; {ident.interval_text};\n[stage] mass and "
            "viscous_friction from k/M_b and b/M_b with the prior's force_constant.")
    camp = out.with_name(out.stem + "-campaign.toml")
    with atomic_write(out) as fh:
        fh.write(dump_toml(data, note))
    with atomic_write(camp) as fh:
        fh.write(dump_toml({"campaign": spec}, f"Campaign ranges from the intervals of {out}.\n"
                           f"  flexbeam campaign {out} --cases 1000 --spec {camp}"))
    return out, camp
