"""Published AUCCESS values (ball tier, PHYRE-B) that the report sets beside
ours. Each row's headline is the number the reproduced paper ("On the
Learning Mechanisms in Physical Reasoning", NeurIPS 2022) prints, with the
table it is printed in; other sources of the same method appear beside it,
each labelled. The paper prints no RAND or DQN: those rows' headline is the
PHYRE paper (Bakhtin et al., NeurIPS 2019, its results table).

The paper's RPIN and Dec [Joint] numbers (Tables 1 and 4: 85.49 / 50.86 and
79.73 / 52.64) are those methods' own fold-0 values; their sources' 10-fold
means (RPIN's model zoo, Qi et al., ICLR 2021; phyre-fwd, Girdhar et al.)
are the labelled others. ``std`` is None where a source gives none, a setup
is missing where it gives no value. The 8-frame TimeSformer is given in the
paper's text as +23.11 within and +48.16 cross over the 1-frame model, that
is 96.64 and 94.18.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

WITHIN, CROSS = "ball_within_template", "ball_cross_template"


@dataclass(frozen=True)
class Published:
    """One source's value: mean (± std), over ``folds`` (a text, e.g.
    "folds 0-9" or "fold 0"); ``ranks``: the candidates a test task ranked
    where the source's protocol is known to differ from 10,000."""

    mean: float
    std: Optional[float] = None
    folds: str = "folds 0-9"
    ranks: Optional[int] = None

    def text(self) -> str:
        return f"{self.mean:.2f}" + (f" ± {self.std:.2f}" if self.std is not None else "")


@dataclass(frozen=True)
class Source:
    """Where a value was printed, and what it printed for each setup.

    reference: where a reader opens it (a paper and its table, a repository
    file, an issue). checked: False where the value could not be read in
    that source here (the PHYRE paper's table is not stored with lfid's
    references); the report says so beside it.
    """

    name: str
    within: Optional[Published] = None
    cross: Optional[Published] = None
    reference: str = ""
    checked: bool = True

    def value(self, eval_setup: str) -> Optional[Published]:
        """The value printed for a ball-tier setup; None for the two-ball
        tier, whose published values are not recorded here."""
        return {WITHIN: self.within, CROSS: self.cross}.get(eval_setup)


@dataclass(frozen=True)
class PublishedRow:
    """A method's headline (``source``: the paper's table where it prints
    one) and the other sources beside it."""

    method: str
    mechanism: str
    headline: Source
    others: tuple = ()

    @property
    def source(self) -> str:
        return self.headline.name

    def value(self, eval_setup: str) -> Optional[Published]:
        return self.headline.value(eval_setup)

    def text(self, eval_setup: str) -> str:
        """The headline, then each other source that gives this setup, labelled."""
        value = self.value(eval_setup)
        parts = [f"{value.text()} ({_named(self.headline)})"] if value is not None else []
        for other in self.others:
            extra = other.value(eval_setup)
            if extra is not None:
                parts.append(f"{_named(other)}: {extra.text()} ({extra.folds})")
        return "; ".join(parts) if parts else "–"

    @property
    def sources(self) -> tuple:
        return (self.headline, *self.others)


def _named(source: Source) -> str:
    return source.name if source.checked else f"{source.name}, unverified"


# Where the values were printed. The reproduced paper's tables are in
# shared/paper (every value below that cites it was read there).
PAPER = "On the Learning Mechanisms in Physical Reasoning (NeurIPS 2022)"
PHYRE_PAPER = ("Bakhtin et al., PHYRE: A New Benchmark for Physical Reasoning (NeurIPS 2019, "
               "arXiv:1908.05656), results table")
PHYRE_ISSUE_15 = "https://github.com/facebookresearch/phyre/issues/15"


_ROWS = (
    # The PHYRE paper's table is not stored here: RAND's value stands unverified.
    PublishedRow("RAND", "-", Source("PHYRE paper", Published(13.7, 0.5), Published(13.0, 5.0),
                                     reference=PHYRE_PAPER, checked=False)),
    PublishedRow("DQN", "LfI (ResNet18 + FiLM action)",
                 # PHYRE's final runs rank 10,000 candidates within, 1,000 cross
                 # (agents/run_experiment.py dqn_ranks; phyre issue 15, which
                 # quotes 36.8 for cross and corroborates these values).
                 Source("PHYRE paper", Published(77.6, 1.1, ranks=10_000),
                        Published(36.8, 9.7, ranks=1_000),
                        reference=f"{PHYRE_PAPER}; the cross value quoted in {PHYRE_ISSUE_15}")),
    PublishedRow("Dec [Joint]", "LfD (pixel, AD)",
                 Source("paper Table 4", Published(79.73, folds="fold 0"),
                        Published(52.64, folds="fold 0"), reference=f"{PAPER}, Table 4"),
                 (Source("phyre-fwd", Published(80.0), Published(40.3),
                         reference="https://github.com/facebookresearch/phyre-fwd (its README's "
                                   "results; Girdhar et al., 2020)",
                         checked=False),)),
    PublishedRow("RPIN", "LfD (object, AD)",
                 Source("paper Tables 1, 4", Published(85.49, folds="fold 0"),
                        Published(50.86, folds="fold 0"), reference=f"{PAPER}, Tables 1 and 4"),
                 (Source("RPIN model zoo", Published(85.2, 0.7), Published(42.2, 7.1),
                         reference="https://github.com/HaozhiQi/RPIN (its model zoo; Qi et al., "
                                   "ICLR 2021)",
                         checked=False),)),
    PublishedRow("ViT", "LfI",
                 Source("paper Tables 1, 4", Published(84.16, 0.30), Published(56.31, 1.95),
                        reference=f"{PAPER}, Tables 1 and 4")),
    PublishedRow("Swin", "LfI",
                 Source("paper Table 4", Published(84.71, 0.33), Published(54.92, 2.30),
                        reference=f"{PAPER}, Table 4")),
    PublishedRow("BEiT", "LfI",
                 Source("paper Table 4", Published(83.59, 0.09), Published(54.07, 1.88),
                        reference=f"{PAPER}, Table 4")),
    PublishedRow("TimeSformer, 1 frame", "-",
                 Source("paper Table 2", Published(73.53), Published(46.02),
                        reference=f"{PAPER}, Table 2")),
    PublishedRow("TimeSformer, 2 simulator frames", "LfD GD",
                 Source("paper Fig. TSF", reference=f"{PAPER}, its figure of AUCCESS against "
                                                    f"frames (no value printed)")),
    PublishedRow("TimeSformer, 4 simulator frames", "LfD GD",
                 Source("paper Table 2", Published(86.75), Published(73.81),
                        reference=f"{PAPER}, Table 2")),
    PublishedRow("TimeSformer, 8 simulator frames", "LfD GD",
                 Source("paper text: +23.11 / +48.16 over 1 frame", Published(96.64),
                        Published(94.18), reference=f"{PAPER}, the text of its section 'LfD under GD'")),
    PublishedRow("PredRNN + TimeSformer, parallel", "LfD AD",
                 Source("paper Table 2", Published(75.22), Published(46.42),
                        reference=f"{PAPER}, Table 2")),
    PublishedRow("PredRNN + TimeSformer, serial", "LfD AD",
                 Source("paper Table 2", Published(64.90), Published(44.33),
                        reference=f"{PAPER}, Table 2")),
)
# MEM, MEM-O, DQN-O and the two-ball tier have published values in the PHYRE
# paper's table, which is not stored here, so none is set beside ours.
PUBLISHED = {row.method: row for row in _ROWS}

# Paper Table 3: test losses of the AD schedules, (within, cross).
PUBLISHED_LOSSES = {
    "PredRNN + TimeSformer, parallel": {"bce": (0.0638, 0.5726), "dynamics": (0.0039, 0.0049)},
    "PredRNN + TimeSformer, serial": {"bce": (0.1285, 0.6554), "dynamics": (0.0003, 0.0021)},
}
