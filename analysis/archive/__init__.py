"""The paper reproduction from the authors' archive: layout, run table, audit, re-evaluation, claims ledger."""
