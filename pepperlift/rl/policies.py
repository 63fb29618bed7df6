"""SB3's DDPG/TD3 policies with LayerNorm in the critic: the lever ``policy.hyperparameters.critic_layer_norm: 1``.

RLPD (Ball et al. 2023) and HIL-SERL normalise the critic's hidden layers so that its Q-values stay bounded when
few demonstrations meet many updates. SB3 has no such option; these classes configure it by overriding only
``make_critic`` (the actor is SB3's). Module-level classes, so a saved zip names them and loads with the plain
SB3 algorithm class (``TD3.load``).
"""

from __future__ import annotations

from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.td3.policies import CnnPolicy, TD3Policy
from torch import nn


class LayerNormCritic(ContinuousCritic):
    """SB3's critic with a LayerNorm after each hidden Linear layer, before its activation (Linear, LayerNorm, ReLU;
    the output layer as it is). The Linear layers keep SB3's initialisation, in SB3's order; a LayerNorm starts as
    the identity of its normalisation (weight 1, bias 0)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        for index, q_net in enumerate(self.q_networks):
            linears = [module for module in q_net if isinstance(module, nn.Linear)]
            layers: list[nn.Module] = []
            for module in q_net:
                layers.append(module)
                if isinstance(module, nn.Linear) and module is not linears[-1]:
                    layers.append(nn.LayerNorm(module.out_features))
            normed = nn.Sequential(*layers)
            self.add_module(f"qf{index}", normed)
            self.q_networks[index] = normed


class _WithLayerNormCritic:
    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormCritic(**critic_kwargs).to(self.device)


class LayerNormMlpPolicy(_WithLayerNormCritic, TD3Policy):
    """``MlpPolicy`` (DDPG's and TD3's) with :class:`LayerNormCritic`."""


class LayerNormCnnPolicy(_WithLayerNormCritic, CnnPolicy):
    """``CnnPolicy`` (DDPG's and TD3's) with :class:`LayerNormCritic`."""


#: SB3's policy name -> the same with LayerNorm in the critic.
LAYER_NORM_POLICIES = {"MlpPolicy": LayerNormMlpPolicy, "CnnPolicy": LayerNormCnnPolicy}
