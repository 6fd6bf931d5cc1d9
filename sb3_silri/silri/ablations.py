"""The paper's ablation that is a class of its own; the others are presets (:data:`sb3_silri.silri.SILRI_PRESETS`)."""

from typing import ClassVar

from sb3_silri.silri.silri import SiLRI


class SiLRIWithoutRL(SiLRI):
    """
    The paper's "w/o RL" ablation: SiLRI whose actor loss is Eq. (10) without its Q term, ``mean d(π(s), μβ(s))``, and
    no actor update before β is fitted; the critics still learn. Every argument is :class:`SiLRI`'s.
    """

    rl_term: ClassVar[bool] = False
