"""What the paper's experiments are, as data: Table I/II's rows and the data tiers their expert
labels come from, Table V's strategies, the SimPO setting, the zero-shot environments, the video
routes, the experiment names. Light on purpose: ``takead experiment --help`` lists the names
without importing the experiments themselves (:mod:`takead.app.experiments`)."""

from __future__ import annotations

# Table V: post-optimisation strategies, each stage switched explicitly (the preset's own may run
# DAgger only); the branch rows keep the preset's stages on one branch
STRATEGIES: dict[str, list[str]] = {
    "dagger-only": ["learner.dagger=true", "learner.simpo=false"],
    "simpo-only": ["learner.dagger=false", "learner.simpo=true"],
    "trajectory-only": ["learner.control=false"],
    "control-only": ["learner.trajectory=false"],
    "both": ["learner.dagger=true", "learner.simpo=true"],
}
# Table III: highway-env environments outside the scenario suite (zero-shot)
ZERO_SHOT = ("highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0")
# what Table III keeps of each zero-shot episode (its score, paired by episode seed across policies)
ZERO_SHOT_EPISODE = ("scenario", "seed", "score", "success", "ended")
# Fig. 5: hard test routes shown before/after post-optimisation (fixed in advance; the videos step
# adds the route post-optimisation improved most and the one it worsened most)
VIDEO_ROUTES = (("obstacle_overtake", 1_000_002), ("two_way_overtake", 1_000_001), ("hard_brake", 1_000_000))
TIMES = "times.json"
SAME_AS = "t5-same-as.json"  # Table V variants that are another run's first round(s): {t5-NAME-sS: that run}
# Table I/II's reference rows: the rule-based baseline, the privileged expert, and the expert through
# the policy's control bins (what the bins can drive)
BASELINES = ("idm", "expert", "expert-binned")
TIERS = {  # what a row's expert labels are (ARCHITECTURE.md's glossary: takeover segment, pre-trigger window, policy sample)
    "takeover": ("takeover.pre_window=0", "takeover.record_policy=false"),        # the segments the expert drove
    "takeover+pre": ("takeover.pre_window=2.0", "takeover.record_policy=false"),  # + hindsight relabels before each trigger
    "every-state": ("takeover.pre_window=2.0", "takeover.record_policy=true"),    # + every policy state: an oracle
}
# The trigger set chosen on val from the trigger study (results/analysis/triggers.md): the
# default preset's (the collision forecast, the stall) and the rule triggers, which need no model of the
# expert's intent (a fleet could run them too)
RULE_TRIGGERS: tuple[str, ...] = tuple(f"takeover.{t}_trigger=true" for t in (
    "red_light", "stop_sign", "speeding", "off_route", "emergency"))
RULES_ROW = (*TIERS["takeover"], *RULE_TRIGGERS)  # takeover segments, more triggers: takead-rules' data
# SimPO on takeover data (issue 37): on top of SIMPO_ROW's round chosen on val, SimPO alone (no more
# DAgger) on that round's takeover samples, both definitions of the dispreferred action y_l; the rest of
# the setting was chosen on val (results/README.md, "Table V on takeover data"; results/val/takeover/
# simpo-screen-s0.json): its own AdamW at 1e-5 with an NLL anchor on y_w, the best val DS averaged
# over both y_l (80.19, tied with the paper's 1e-6 on DAgger's AdamW at 80.17; every setting was
# below the DAgger round's own 83.62)
SIMPO_ROW = "takead"
# SimPO alone, offline on one round's takeover samples, with its own AdamW (both SimPO experiments)
SIMPO_OFFLINE: tuple[str, ...] = ("learner.dagger=false", "learner.simpo=true", "learner.simpo_data=takeover",
                                  "learner.simpo_optimizer=own")
SIMPO_SETTING: tuple[str, ...] = (*SIMPO_OFFLINE, "learner.simpo_lr=1e-5", "learner.simpo_anchor=1.0")
SIMPO_REJECTED = ("argmax", "recorded")
# The decisive test of SimPO (takead.app.simpo_arms): on top of ARMS_ROW's round chosen on val,
# SIMPO_OFFLINE, each arm adds one thing: (a) the NLL of the expert's choice y_w alone; (b) the
# preference alone, on the pairs where y_l is not y_w; (c) both (the anchor on every sample, the
# paper's preference term). Each at every LR of ARMS_LRS, chosen on val.
ARMS_ROW = "takead-rules"
SIMPO_ARMS: dict[str, tuple[str, ...]] = {
    "anchor": ("learner.simpo_anchor=1.0", "learner.simpo_preference=0.0"),
    "simpo": ("learner.simpo_anchor=0.0", "learner.simpo_pairs=disagree"),
    "both": ("learner.simpo_anchor=1.0",),
}
ARMS_LRS: tuple[float, ...] = (1e-5, 1e-4)
# Arm (d) of the decisive test: SimPO inside every round, as the paper's Algorithm 1 (each round
# DAgger on everything so far, then SimPO on that round's takeover samples), with ARMS_ROW's data and
# the offline arm chosen on val: the preference alone, y_l = argmax, 1e-5 (the best 2-seed val mean,
# 87.33 DS; results/runs/simpo-arms.json)
ROUND_SIMPO_ROW = "takead-rules-simpo"
ROUND_SIMPO: tuple[str, ...] = (*(o for o in SIMPO_OFFLINE if o != "learner.dagger=false"), "learner.simpo_lr=1e-5",
                                "learner.simpo_rejected=argmax", *SIMPO_ARMS["simpo"])
PAPER_ROW = "takead-paper"
ORACLE_ROW = "dagger-all"
# Table I/II's post-optimised rows, each run as {row}-s{S} from il-s{S}: its ``--set`` overrides on
# the preset (the paper's row: ``takead.app.paper.paper_post_overrides``, whatever the preset's defaults are)
ROWS: dict[str, tuple[str, ...]] = {
    "takead": TIERS["takeover"],
    "takead+pre": TIERS["takeover+pre"],
    "takead-rules": RULES_ROW,
    ROUND_SIMPO_ROW: (*RULES_ROW, *ROUND_SIMPO),  # the same data; DAgger, then SimPO, in every round
    ORACLE_ROW: TIERS["every-state"],
    PAPER_ROW: (),
}
# the row behind Tables III and IV, Fig. 5 (against IL seed 0) and Table V's round-1 takeovers: they
# were computed from the oracle run; switching them to `takead` is this one line
REFERENCE_ROW = ORACLE_ROW
EXPERIMENTS = ("baselines", "il", *ROWS, "strategies", "simpo", "simpo-arms", "ablation", "zeroshot", "probe",
               "videos", "all")
