"""The wire: app/contract, the problem documents a refusal answers, the published OpenAPI document."""
