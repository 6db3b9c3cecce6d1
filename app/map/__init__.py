"""The fleet engineers' map page (``/map``): Leaflet from node_modules, our own static JS/CSS, a config endpoint."""
