"""A campaign's interruption, without the campaign's imports (the CLI catches it for every
command; a single run should not load the campaign's modules for it)."""


class CampaignInterrupted(RuntimeError):
    """The campaign stopped before its last case (the Dask cluster was lost); the rows that
    finished are in the journal, and ``--resume`` finishes the rest."""
