# takead: the method: learns from takeover segments only, what a fleet's disengagement log holds.
# The same demos, imitation pre-training, triggers and learner as dagger-all; the expert labels only
# the states it drove in each takeover (no pre-trigger relabels, no labels where it did not take over).
extends: dagger-all
takeover:
  pre_window: 0.0
  record_policy: false
