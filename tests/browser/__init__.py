"""The map page: its ES modules, the table it reads, and the page itself in a real headless Chromium."""
