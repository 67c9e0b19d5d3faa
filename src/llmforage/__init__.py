"""llmforage: decentralized swarm-robot foraging with language models (CPFA, GA-CPFA, LLM-Foraging)."""

__version__ = "0.1.0"
