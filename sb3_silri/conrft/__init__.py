from sb3_silri.conrft.conrft import ConRFT, bc_q_actor_loss, calibrated_cql_penalty, monte_carlo_returns
from sb3_silri.conrft.policies import CnnPolicy, ConRFTPolicy, MlpPolicy, MultiInputPolicy

__all__ = [
    "CnnPolicy",
    "ConRFT",
    "ConRFTPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "bc_q_actor_loss",
    "calibrated_cql_penalty",
    "monte_carlo_returns",
]
