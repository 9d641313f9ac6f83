"""Batched MuZero-style tree search over a learned model (SPEC §6)."""

from comet.mcts.search import NodeEval, SearchConfig, SearchModel, SearchResult, run_search

__all__ = ["NodeEval", "SearchConfig", "SearchModel", "SearchResult", "run_search"]
