"""The two-loop controller as one object: design, planner and explicit law, with plan, simulate, certify and campaign."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, load_config

__all__ = ["TwoLoop"]


@dataclass(frozen=True)
class TwoLoop:
    r"""C1 of the paper for one configuration: the inner law (16)-(18) with its design, the
    time-optimal outer loop (28)-(31) and, optionally, the explicit law (29).

    Build it with :meth:`from_config`; every method returns the library's result objects
    (:class:`~flexbeam.outer.timeoptimal.Plan`,
    :class:`~flexbeam.simulation.closed_loop.SimulationResult`,
    :class:`~flexbeam.inner.peak.L1Certificate`,
    :class:`~flexbeam.campaign.execute.CampaignRun`).

    Attributes
    ----------
    config : Config
    design : InnerDesign
        ``design.certificate`` is Lemma 1 (continuous time), ``design.reference_input_limit``
        the budget :math:`\bar u_r` that the planner uses.
    planner : TimeOptimalPlanner
        On the grid ``[outer] sample_period`` with X' and the budget.
    law : ExplicitLaw or None
        Checked against this configuration when given (``check_law_matches``).
    law_path : str or None
        The file the law came from (campaign workers read its bytes).

    Examples
    --------
    >>> import flexbeam
    >>> c1 = flexbeam.TwoLoop.from_config("configs/hiwin.toml")
    >>> round(c1.plan(0.4).t_f, 3)
    0.495
    """

    config: Config
    design: object
    planner: object
    law: object = None
    law_path: str | None = None

    @classmethod
    def from_config(cls, config: Config | str | Path, law: str | Path | None = None
                    ) -> TwoLoop:
        """Design the inner loop and set up the planner for ``config`` (a :class:`Config` or
        a TOML path), and load the explicit law file ``law`` if given.

        Raises
        ------
        ConfigError
            For a bad configuration file.
        DesignError
            When the design or the outer loop cannot be computed.
        LawFileError
            For a law file that is unreadable, corrupted or built for another configuration.
        """
        from .inner.design import design_inner
        from .outer.setup import load_law, planner_for

        cfg = config if isinstance(config, Config) else load_config(config)
        design = design_inner(cfg)
        planner, _ = planner_for(cfg, design=design, horizon_guesses=True)
        explicit = None if law is None else load_law(cfg, law, design=design)
        return cls(config=cfg, design=design, planner=planner, law=explicit,
                   law_path=None if law is None else str(law))

    @property
    def lemma_1_certified(self) -> bool:
        """Lemma 1 holds for the design: the paper's certificate, in continuous time on one
        mode, of the switching law. A linear law (``switching = "none"``) has no Omega, so
        this is False for it; the certificate of the loop as it runs, on the declared truth,
        is :meth:`certify` (what ``flexbeam design`` reports)."""
        return self.design.certified

    def plan(self, target: float, start=None):
        """The least-effort minimum-time plan (28) from ``start`` (default: at rest at 0) to
        rest at the tip target ``target`` (m)."""
        x0 = self.planner.grid.rest_state(0.0) if start is None else np.asarray(start, float)
        return self.planner.solve(x0, float(target))

    def simulate(self, *, duration: float, target: str | float = "square:0,0.4@15",
                 disturbance: str = "none", seed: int = 0, engine: str = "c"):
        """C1 on the truth plant of the configuration (sensors, friction, ``[simulation]
        truth_modes``), from rest at 0, for ``duration`` s.

        Parameters
        ----------
        target : str or float
            A target spec as ``flexbeam simulate --target`` (``square:P0,P1@H``, ``step:P``)
            or a position (m).
        disturbance : str
            A spec as ``flexbeam simulate --disturbance`` (``none``, ``square:A@F``,
            ``file:PATH``, ...).
        """
        from .simulation.closed_loop import simulate_c1
        from .simulation.disturbance import parse_disturbance
        from .simulation.targets import parse_target

        tgt = parse_target(str(target))
        dist = parse_disturbance(disturbance, self.config.disturbance_bound, seed=seed)
        dist.check_sample_rate(self.config.inner.sample_rate)
        return simulate_c1(self.config, duration=float(duration), target=tgt,
                           disturbance=dist, design=self.design, engine=engine,
                           noise_seed=seed, law=self.law)

    def compare(self, *, duration: float = 30.0, target: str | float = "square:0,0.4@15",
                disturbance: str = "none", seed: int = 0, out: str | Path | None = None,
                fastest: bool = True):
        """C1 (with this object's design and law) and every baseline on the same move
        (``flexbeam compare``); with ``out``, the metrics, figures and report are written
        there. ``fastest`` adds the fastest ZV, ZVD and jerk-limited tunings inside X
        (:func:`~flexbeam.baselines.fastest.fastest_tuning`, cached). Returns a
        :class:`~flexbeam.analysis.compare.Comparison`."""
        from .analysis.compare import compare, write_comparison
        from .files import check_writable_folder
        from .simulation.disturbance import parse_disturbance
        from .simulation.targets import parse_target

        folder = None if out is None else check_writable_folder(out, "out")
        dist = parse_disturbance(disturbance, self.config.disturbance_bound, seed=seed)
        dist.check_sample_rate(self.config.inner.sample_rate)
        result = compare(self.config, duration=float(duration), target=parse_target(str(target)),
                         disturbance=dist, seed=seed, law=self.law, design=self.design,
                         description=f"target {target}; disturbance {disturbance}",
                         fastest=fastest)
        if folder is not None:
            write_comparison(result, self.config, folder)
        return result

    def certify(self, references: str = "moves", combinations: bool = False,
                exact: bool = False):
        """The certificate of the sampled loop on the declared truth.

        Parameters
        ----------
        references : {"moves", "admissible"}
            ``"moves"``: over the rest-to-rest moves the outer loop sends
            (:func:`~flexbeam.inner.moves.move_certificate`, N36; with its
            ``disturbance_reach``); ``"admissible"``: over every reference within X' and the
            budget (:func:`~flexbeam.inner.peak.l1_certificate`, N30).
        combinations : bool
            Every combination of the frequency vertices, not only all-low / all-high.
        exact : bool
            With ``"moves"``: every move length, from the plan's critical regions
            (:func:`~flexbeam.inner.moves.exact_move_family`), not a grid of lengths.
        """
        if references == "moves":
            from .inner.moves import exact_move_family, move_certificate

            family = (exact_move_family(self.config, self.design, planner=self.planner)
                      if exact else None)
            return move_certificate(self.config, self.design, family=family,
                                    combinations=combinations)
        if references == "admissible":
            from .inner.peak import l1_certificate

            return l1_certificate(self.config, self.design, combinations=combinations)
        raise ValueError(f"references = {references!r}: must be 'moves' or 'admissible'")

    def campaign(self, spec, *, cases: int, seed: int = 0,
                 controllers: tuple[str, ...] = ("c1",), workers: int | None = None,
                 scheduler: str | None = None, progress: bool = False):
        """A robustness campaign (``flexbeam campaign``) of this configuration (and its
        explicit law, if any) against ``spec`` (a :class:`CampaignSpec` or a TOML path)."""
        from .campaign import load_spec, run_campaign

        spec = load_spec(spec) if isinstance(spec, (str, Path)) else spec
        source = Path(self.config.source)
        if not source.is_file():
            raise ValueError(f"campaign: the configuration's source {str(source)!r} is not a "
                             f"file (the workers read its text); load it with load_config")
        text = source.read_text(encoding="utf-8")
        law_bytes = Path(self.law_path).read_bytes() if self.law_path else None
        return run_campaign(text, str(self.config.source), spec, cases=int(cases),
                            seed=int(seed), controllers=list(controllers), workers=workers,
                            scheduler=scheduler, progress=progress, law_bytes=law_bytes)
