"""One case of a finished campaign, run again from its seed (``flexbeam simulate --case-of``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["ReplayedCase", "replay_case"]


@dataclass(frozen=True)
class ReplayedCase:
    """The run of one campaign case.

    Attributes
    ----------
    result : SimulationResult
    case : Case
        The case as the campaign drew it (:func:`~flexbeam.campaign.spec.sample_case`).
    move, disturbance : str
        The case's move and disturbance in words.
    """

    result: object
    case: object
    move: str
    disturbance: str


def replay_case(folder, case_id: int, config_path, controller: str,
                law_path=None) -> ReplayedCase:
    """Run case ``case_id`` of the campaign written in ``folder`` with ``controller``, on the
    configuration ``config_path``, which must be the campaign's own (its text is compared with
    the copy in ``campaign.json``). ``law_path`` (default: the campaign's law, if any) runs
    C1's outer loop from an explicit law.

    Raises
    ------
    ValueError
        For a folder without a complete campaign, a case id outside the campaign, a different
        configuration, or a law that does not match.
    """
    from ..config import load_config
    from ..outer.setup import load_law
    from .cases import Controllers, simulate_case
    from .spec import sample_case, spec_from_dict
    from .store import read_run

    meta = read_run(folder)
    if not 0 <= case_id < meta["cases"]:
        raise ValueError(f"--case-of ID = {case_id}: the campaign has cases "
                         f"0..{meta['cases'] - 1}")
    text = Path(config_path).read_text()
    if text != meta["config_text"]:
        raise ValueError(f"CONFIG = {str(config_path)!r}: differs from the configuration of the "
                         f"campaign in {folder} (its copy is campaign.json's config_text)")
    spec = spec_from_dict(meta["spec"])
    cfg = load_config(config_path)
    law_path = law_path or meta.get("law")
    try:
        law = None if law_path is None else load_law(cfg, law_path)
    except ValueError as exc:
        raise ValueError(f"--law: {exc}") from None
    ctl = Controllers.build(cfg, law)
    modes = max(spec.truth_modes or ctl.cfg.simulation.truth_modes, ctl.cfg.modes)
    case = sample_case(spec, meta["seed"], case_id, modes)
    r, _, shape = simulate_case(ctl, case, controller, spec.duration)
    return ReplayedCase(result=r, case=case, move=f"{case.target} from {case.start}",
                        disturbance=f"{shape}:{case.level:.4g} d (case {case_id})")
