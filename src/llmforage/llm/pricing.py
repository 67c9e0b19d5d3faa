"""Estimated API cost of LLM calls: USD per million tokens (input, output), per model.

Public list prices of OpenAI's models at the time of writing (standard tier, no caching discount); a
dated snapshot name (``gpt-5-mini-2025-08-07``) uses its family's price. Override with ``prices=`` on a
backend when they change. An embedded model costs nothing; a model missing here has no estimate (None).
"""

from __future__ import annotations

PRICES_PER_MILLION: dict[str, tuple[float, float]] = {
    "gpt-5": (1.25, 10.00),
    "gpt-5-mini": (0.25, 2.00),
    "gpt-5-nano": (0.05, 0.40),
    "gpt-4.1": (2.00, 8.00),
    "gpt-4.1-mini": (0.40, 1.60),
    "gpt-4.1-nano": (0.10, 0.40),
    "gpt-4o": (2.50, 10.00),
    "gpt-4o-mini": (0.15, 0.60),
}


def model_prices(model: str) -> tuple[float, float] | None:
    """The price pair of ``model`` or of the longest known family name it starts with."""
    if model in PRICES_PER_MILLION:
        return PRICES_PER_MILLION[model]
    families = [name for name in PRICES_PER_MILLION if model.startswith(name + "-")]
    return PRICES_PER_MILLION[max(families, key=len)] if families else None


def cost_usd(prices: tuple[float, float] | None, tokens_in: int, tokens_out: int) -> float | None:
    if prices is None:
        return None
    return (tokens_in * prices[0] + tokens_out * prices[1]) / 1e6
