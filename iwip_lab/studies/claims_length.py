"""Every claim checked again on runs twice as long: a verdict (or a condition) that changes is fragile.

The issue's rule: a verdict that flips within a factor 2 of the run's length is marked fragile. The
reproduction reruns :data:`LENGTH_GROUPS` at :data:`RUN_LENGTH_FACTOR` times each run's length and
evaluates every claim on them; :func:`with_length` keeps each claim's verdict (at the run's length)
and adds the long runs' verdict, numbers and margins, and the fragile reason when they differ.
Scenario 2's runs at twice their length are in the main plan (its family table shows both lengths),
so its claims carry their length check already and are not checked twice.
"""

from __future__ import annotations

from collections.abc import Sequence

from iwip_lab.studies.claim_criteria import Claim, with_variant

RUN_LENGTH_FACTOR = 2.0
"""The long runs' length, in multiples of each run's own."""
LENGTH_GROUPS = ("s1-case1", "s1-case2", "s3", "exp1", "exp2", "exp1-ideal")
"""The reproduction's groups rerun at :data:`RUN_LENGTH_FACTOR` times their length."""
BASE_LABEL = "the run's length"
LONG_LABEL = f"x{RUN_LENGTH_FACTOR:g} length"


def with_length(claims: Sequence[Claim], long: Sequence[Claim]) -> list[Claim]:
    """``claims`` (at the runs' length) each with the same claim on the long runs (``long``, in the
    same order; a claim "not checked" there, as scenario 2's are, is left as it is). The evidence
    gains only the long runs' verdict; their numbers and margins are kept, prefixed by the length."""
    if [c.key for c in claims] != [c.key for c in long]:
        raise ValueError("the long runs' claims are not the same claims in the same order")
    reason = f"changes with run length (x1 vs {LONG_LABEL})"
    return [with_variant(c, lc, BASE_LABEL, LONG_LABEL, reason, brief=True) for c, lc in zip(claims, long, strict=True)]
