# Training regime "steering-tune" (issue 22, arm 4: RL from a good clone): the steering regime
# fine-tuning a clone of the memoryless teacher (`--init-model`, e.g. the model file of
# `realizability --view flock-view --teacher-param stop_turn=false ... --dagger-rounds 8`, exported
# with `realizability --export`), with the supervised weight cut to 1 (steering: 10) so that the
# TD term can move the policy past its teacher, as the shipped model's second stage did.
# Units: decisions (one action of one environment, 5 steps).
extends: steering
regime: steering-tune
learner:
  margin_weight: 1.0  # TD and supervised gradients of the same size (steering: 10)
demos:
  pretrain_updates: 0  # the initial weights are a trained clone already: no pre-training
