"""The paper's claims in the paper's order: every check and :func:`evaluate`.

The checks live in :mod:`iwip_lab.studies.claims_simulations` (scenarios 1-3) and
:mod:`iwip_lab.studies.claims_experiments` (the testbed's experiments); what a claim is and the
criteria they share in :mod:`iwip_lab.studies.claim_criteria`.
"""

from __future__ import annotations

from collections.abc import Callable

from iwip_lab.studies.claim_criteria import Claim, Results
from iwip_lab.studies.claims_experiments import EXPERIMENT_CHECKS
from iwip_lab.studies.claims_simulations import (
    check_s1_best_mu_eps,
    check_s1_best_pair,
    check_s1_stabilises,
    check_s1_unstable_mu_eps,
    check_s2_200,
    check_s2_reaching,
    check_s3_rejection,
)

CHECKS: tuple[Callable[[Results], Claim], ...] = (
    check_s1_stabilises,
    check_s1_best_pair,
    check_s1_best_mu_eps,
    check_s1_unstable_mu_eps,
    check_s2_200,
    check_s2_reaching,
    check_s3_rejection,
    *EXPERIMENT_CHECKS,
)


def evaluate(r: Results) -> list[Claim]:
    """Every claim's check, in the paper's order."""
    return [check(r) for check in CHECKS]
