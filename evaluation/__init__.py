"""Evaluation (not shipped): the harnesses that score the add-on. evaluate (held-out motion through
simulated camera protocols, or one Result against a truth), rendered (the whole product chain on
the rendered benchmark) and plausibility (real video, no ground truth). Imports core and training
(its simulation, metrics, synthetic walks and observation cache); training never imports evaluation."""
