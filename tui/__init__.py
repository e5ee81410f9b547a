"""The Textual dashboard: one data model fed by a live bus source or an MCAP replay source."""
