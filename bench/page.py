"""The dashboard page's stream subscription, shared by the benches: its plotted columns, its
stream URL query and the view the server parses from that query."""

from __future__ import annotations

from typing import Any

PAGE_COLUMNS = "t,theta1,theta1d,theta1_dot,theta2_dot,tau,voltage,sigma,k1,k2"  # web/js/plots.js PLOT_COLUMNS
PAGE_QUERY = f"?format=binary&columns={PAGE_COLUMNS}&max_rate=1000"  # web/js/main.js


def page_view() -> Any:
    """The page's stream view: :data:`PAGE_QUERY` parsed as the server parses a stream URL's
    query (``server.streaming.view.StreamView``), for the in-process benches' clients."""
    from urllib.parse import parse_qs

    from server.streaming.view import parse_view

    return parse_view(parse_qs(PAGE_QUERY.removeprefix("?")))
