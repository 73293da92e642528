"""Site adaptation in the background: each camera with ``adaptation.enabled`` collects its own
frames and is switched to weights fine-tuned on them (``site.SiteAdapter``, ``collector.FrameCollector``)."""

from service.adaptation.collector import FrameCollector
from service.adaptation.site import SiteAdapter, adapt_command

__all__ = ["FrameCollector", "SiteAdapter", "adapt_command"]
