"""Published AUCCESS values (ball tier, PHYRE-B) that the report sets beside
ours, each row naming its source: the PHYRE paper (Bakhtin et al., NeurIPS
2019, its results table: RAND, DQN), Girdhar et al.'s forward-prediction
paper and code (phyre-fwd: Dec [Joint]), RPIN's model zoo (Qin et al., ICLR
2021) and the reproduced paper ("On the Learning Mechanisms in Physical
Reasoning", NeurIPS 2022: its Tables 1-4 and text).

Values are means over folds 0-9 unless ``folds`` says otherwise; ``std`` is
None where the source gives none, and a setup is missing where it gives no
value. ``approximate`` marks a value read off a figure (none at present: the
8-frame TimeSformer is given in the paper's text as +23.11 within and +48.16
cross over the 1-frame model, that is 96.64 and 94.18).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class Published:
    """mean (± std) over folds 0-9; fold0: the fold-0 value where the source gives it."""

    mean: float
    std: Optional[float] = None
    approximate: bool = False
    fold0: Optional[float] = None

    def text(self) -> str:
        if self.approximate:
            return f"~{self.mean:.0f}"
        return (f"{self.mean:.2f}" + (f" ± {self.std:.2f}" if self.std is not None else "")
                + (f" (fold 0: {self.fold0:.2f})" if self.fold0 is not None else ""))


@dataclass(frozen=True)
class PublishedRow:
    method: str
    mechanism: str
    source: str
    within: Optional[Published] = None
    cross: Optional[Published] = None

    def value(self, eval_setup: str) -> Optional[Published]:
        return self.within if eval_setup == "ball_within_template" else self.cross


_ROWS = (
    PublishedRow("RAND", "-", "PHYRE paper", Published(13.7, 0.5), Published(13.0, 5.0)),
    PublishedRow("DQN", "LfI (ResNet18 + FiLM action)", "PHYRE paper", Published(77.6, 1.1),
                 Published(36.8, 9.7)),
    PublishedRow("Dec [Joint]", "LfD (pixel, AD)", "phyre-fwd", Published(80.0, fold0=79.73),
                 Published(40.3, fold0=52.64)),
    PublishedRow("RPIN", "LfD (object, AD)", "RPIN model zoo", Published(85.2, 0.7, fold0=85.49),
                 Published(42.2, 7.1, fold0=50.86)),
    PublishedRow("ViT", "LfI", "paper Table 1/4", Published(84.16, 0.30), Published(56.31, 1.95)),
    PublishedRow("Swin", "LfI", "paper Table 4", Published(84.71, 0.33), Published(54.92, 2.30)),
    PublishedRow("BEiT", "LfI", "paper Table 4", Published(83.59, 0.09), Published(54.07, 1.88)),
    PublishedRow("TimeSformer, 1 frame", "-", "paper Table 2", Published(73.53), Published(46.02)),
    PublishedRow("TimeSformer, 2 simulator frames", "LfD GD", "paper Fig. TSF"),
    PublishedRow("TimeSformer, 4 simulator frames", "LfD GD", "paper Table 2", Published(86.75),
                 Published(73.81)),
    PublishedRow("TimeSformer, 8 simulator frames", "LfD GD",
                 "paper text: +23.11 / +48.16 over 1 frame", Published(96.64), Published(94.18)),
    PublishedRow("PredRNN + TimeSformer, parallel", "LfD AD", "paper Table 2", Published(75.22),
                 Published(46.42)),
    PublishedRow("PredRNN + TimeSformer, serial", "LfD AD", "paper Table 2", Published(64.90),
                 Published(44.33)),
)
PUBLISHED = {row.method: row for row in _ROWS}

# Paper Table 3: test losses of the AD schedules, (within, cross).
PUBLISHED_LOSSES = {
    "PredRNN + TimeSformer, parallel": {"bce": (0.0638, 0.5726), "dynamics": (0.0039, 0.0049)},
    "PredRNN + TimeSformer, serial": {"bce": (0.1285, 0.6554), "dynamics": (0.0003, 0.0021)},
}
