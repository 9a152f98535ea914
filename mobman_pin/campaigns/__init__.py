"""Robustness campaigns: many runs of a scenario with drawn parameters, on Dask.

* :mod:`~mobman_pin.campaigns.spec`: campaign files, parameters, sampling;
* :mod:`~mobman_pin.campaigns.run`: running them on a Dask cluster, Parquet, resume;
* :mod:`~mobman_pin.campaigns.report`: summary.md and its figures.

Running and reading the results need the ``campaigns`` extra, the report's figures also the
``figures`` extra (``pip install 'mobman-pin[campaigns,figures]'``).
"""

from typing import TYPE_CHECKING

from mobman_pin._lazy import lazy_exports

if TYPE_CHECKING:
    from mobman_pin.campaigns.parameters import register_parameter
    from mobman_pin.campaigns.report import write_report
    from mobman_pin.campaigns.run import run_campaign
    from mobman_pin.campaigns.spec import Campaign, load_campaign, parse_campaign, toml_dumps
    from mobman_pin.campaigns.table import load_results as load
    from mobman_pin.exceptions import CampaignError
else:
    __getattr__, __dir__ = lazy_exports(__name__, {
        "Campaign": "mobman_pin.campaigns.spec",
        "CampaignError": "mobman_pin.exceptions",
        "load": "mobman_pin.campaigns.table:load_results",
        "load_campaign": "mobman_pin.campaigns.spec",
        "parse_campaign": "mobman_pin.campaigns.spec",
        "register_parameter": "mobman_pin.campaigns.parameters",
        "run_campaign": "mobman_pin.campaigns.run",
        "toml_dumps": "mobman_pin.campaigns.spec",
        "write_report": "mobman_pin.campaigns.report",
    })

__all__ = ["Campaign", "CampaignError", "load", "load_campaign", "parse_campaign",
           "register_parameter", "run_campaign", "toml_dumps", "write_report"]
