"""The paper's baselines that are not a variant of COMET's own networks (SPEC §9)."""
