# Training regime "filter-dqfd-bf16-w1": does the imitation term cap the policy? The
# filter-dqfd-bf16 run flattened at a held-out mean of ~0.5 past 1.9 M decisions. Its learner
# weights the softmax cross-entropy toward the snapped complex rule 10x, on the demonstrations
# and (label_agent) on every own transition, although that expert's label changes at most
# decisions and the policy's skill came from its TD term (docs/results/dqn_filter_dqfd.md,
# session 4; imitation-only fine-tuning lost it). This regime fine-tunes that run's last snapshot
# (2,150,000 decisions: `init` of stage 2 in recipe_default.yaml; by hand, `train --config
# filter-dqfd-bf16-w1 --init-model FILE`; its sha256, not its path, is in the hash) with the
# supervised weight cut to 1 and no pre-training; everything else is filter-dqfd-bf16's: same
# seed, scenes, episodes that violations end, demonstrations, labels, replay, exploration,
# learning rate.
# Units: decisions (one action of one environment, 5 steps).
extends: filter-dqfd-bf16
regime: filter-dqfd-bf16-w1
learner:
  margin_weight: 1.0  # supervised weight 1 (10 in filter-dqfd-bf16): TD and supervised gradients of the same size
demos:
  pretrain_updates: 0  # the initial weights already come from a trained policy: no pre-training
