"""The app's domains in process: batches, segments, road ahead, vehicles, migrations, the worker, the guard."""
