"""Plots (matplotlib, Agg backend): predictions over the BEV, the pre-training curves and sample
(:mod:`bevtraj.viz.pretrain`) and the embedded world's scene preview (:mod:`bevtraj.viz.sim_preview`)."""
