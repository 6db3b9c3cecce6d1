"""Debian's Chromium (``make browser``), as the map's tests and its benchmark launch it through Playwright."""

CHROMIUM = "/usr/bin/chromium"
#: Headless, and nothing that would reach outside the machine (updates, sync, QUIC probes).
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
