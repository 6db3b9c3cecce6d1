"""Road events (issue 11): localized features (potholes, bumps, joints) pooled across passes."""
