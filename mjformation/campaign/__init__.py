"""Safety campaigns: randomized scenarios run in bulk, journaled, reported (docs/campaign.md).

    from mjformation.campaign import load_ranges, run_campaign
    result = run_campaign("out", episodes=100, seed=0, workers=2)

:func:`generate` gives episode k of a campaign seed as scenario TOML; :func:`replay` reruns a
saved failing episode and returns its record.
"""

from mjformation.campaign.episode import replay
from mjformation.campaign.generator import Episode, GeneratorError, generate
from mjformation.campaign.ranges import Ranges, RangesError, load_ranges
from mjformation.campaign.runner import CampaignError, CampaignResult, run_campaign

__all__ = [
    "CampaignError",
    "CampaignResult",
    "Episode",
    "GeneratorError",
    "Ranges",
    "RangesError",
    "generate",
    "load_ranges",
    "replay",
    "run_campaign",
]
