"""Per-evaluator trial order: randomized, counterbalanced, reproducible from the session seed.

Conditions are shuffled per evaluator with a generator seeded by ``(session seed, evaluator
position)``. Within each condition the variants are driven back to back in the order of one row
of a balanced Latin square (Williams design): the row is ``(evaluator + condition index)``
modulo the number of rows (the index in the session's condition list), so for every condition,
across consecutive evaluators, each variant comes equally often in each position and after each
other variant; each evaluator's orders also alternate from condition to condition. Blind labels
("Vehicle A", "Vehicle B", …) are assigned to the variants by a seeded permutation. A session's
reference vehicle (:data:`REFERENCE_LABEL`) comes first in every condition's block, before the
counterbalanced variants, so each evaluator drives it just before the vehicles they compare
with it.

Replicates (:func:`replicated_order`): a session may have every vehicle × condition driven r
times. The order is r rounds, each a complete order as above (the conditions shuffled anew,
the Latin-square rows shifted by the round), so the replicates of a trial lie a round apart;
where a round would begin with the trial the previous one ended with, its first two
conditions are swapped (or, with a single condition, the previous row is used again), so no
trial is ever followed by its own replicate. With a reference, every condition's block in
every round starts with the reference (its trials carry the round's replicate number), so
the reference is driven again just before the vehicles each time a condition comes up; the
reference then always stands between two rounds' blocks of one condition, and a vehicle is
never followed by its own replicate.
"""

from __future__ import annotations

import random
import string

MAX_VARIANTS = len(string.ascii_uppercase)
REFERENCE_LABEL = "Reference"
"""The reference vehicle's label (never blinded: its name is shown too)."""


def williams_rows(n: int) -> list[list[int]]:
    """Rows of a balanced Latin square for ``n`` treatments (``n`` rows if even, ``2n`` if odd).

    Every treatment appears once per row and once per column (per half for odd ``n``), and every
    ordered pair of distinct treatments is adjacent equally often over all rows.
    """
    if n < 1:
        raise ValueError("need at least one treatment")
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    rows = [[(value + shift) % n for value in first] for shift in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def trial_order(
    seed: int,
    evaluator_position: int,
    n_variants: int,
    condition_ids: list[str],
    reference: bool = False,
) -> list[tuple[int, str]]:
    """The ordered ``(variant index, condition id)`` pairs one evaluator drives.

    With ``reference`` each condition's block starts with the reference vehicle, variant index
    ``n_variants``; the variants follow in the same counterbalanced order as without it.
    """
    return [
        (variant, condition)
        for variant, condition, _ in replicated_order(
            seed, evaluator_position, n_variants, condition_ids, 1, reference
        )
    ]


def replicated_order(
    seed: int,
    evaluator_position: int,
    n_variants: int,
    condition_ids: list[str],
    replicates: int,
    reference: bool = False,
) -> list[tuple[int, str, int]]:
    """The ordered ``(variant index, condition id, replicate)`` triples one evaluator drives:
    ``replicates`` rounds of every variant × condition (module docstring). The first round is
    :func:`trial_order`'s order. With ``reference`` every condition's block of every round
    starts with the reference, variant index ``n_variants``, numbered with the round.
    ``ValueError`` when a single variant × condition is to be replicated without a reference
    (its replicates could only follow each other)."""
    if replicates < 1:
        raise ValueError("replicates must be >= 1")
    if replicates > 1 and not reference and n_variants * len(condition_ids) < 2:
        raise ValueError("one vehicle in one condition: its replicates would follow each other")
    rng = random.Random(f"{seed}:{evaluator_position}")
    rows = williams_rows(n_variants)
    order: list[tuple[int, str, int]] = []
    for round_index in range(replicates):
        indices = list(range(len(condition_ids)))
        rng.shuffle(indices)
        last = order[-1] if order else None
        if last is not None and len(indices) > 1 and condition_ids[indices[0]] == last[1]:
            indices[0], indices[1] = indices[1], indices[0]
        for k, index in enumerate(indices):
            row = rows[(evaluator_position + index + round_index) % len(rows)]
            if reference:
                # the reference opens the block: no variant follows its own replicate
                order.append((n_variants, condition_ids[index], round_index + 1))
            elif k == 0 and last is not None and (row[0], condition_ids[index]) == last[:2]:
                # a single condition: start this round with another vehicle than the last
                row = next(r for r in rows if r[0] != last[0])
            order.extend((variant, condition_ids[index], round_index + 1) for variant in row)
    return order


def blind_labels(seed: int, n_variants: int) -> list[str]:
    """``"Vehicle X"`` labels for variants 0..n-1, letters assigned by a seeded permutation."""
    if not 1 <= n_variants <= MAX_VARIANTS:
        raise ValueError(f"n_variants must be 1..{MAX_VARIANTS}")
    letters = list(string.ascii_uppercase[:n_variants])
    random.Random(f"{seed}:labels").shuffle(letters)
    return [f"Vehicle {letter}" for letter in letters]


def set_order(
    seed: int, evaluator_position: int, condition_ids: list[str], replicates: int
) -> list[tuple[str, int]]:
    """The ordered ``(condition id, replicate)`` sets one evaluator of a difference test
    answers: ``replicates`` rounds of every condition, each round shuffled anew (seeded by the
    session seed and the evaluator's position); a round does not begin with the condition the
    previous one ended with (where there are two conditions or more)."""
    if replicates < 1:
        raise ValueError("replicates must be >= 1")
    rng = random.Random(f"{seed}:{evaluator_position}:sets")
    order: list[tuple[str, int]] = []
    for round_index in range(replicates):
        shuffled = list(condition_ids)
        rng.shuffle(shuffled)
        if order and len(shuffled) > 1 and shuffled[0] == order[-1][0]:
            shuffled[0], shuffled[1] = shuffled[1], shuffled[0]
        order.extend((condition, round_index + 1) for condition in shuffled)
    return order


def presentation_seed(seed: int, condition_id: str, replicate: int) -> int:
    """The seed of the counterbalanced serving orders of one condition's sets in one replicate
    (:func:`backend.panel.discrimination.presentation_orders`)."""
    return random.Random(f"{seed}:{condition_id}:{replicate}:orders").getrandbits(53)
