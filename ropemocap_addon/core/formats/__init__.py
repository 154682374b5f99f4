"""Readers and writers of capture files. Every reader returns a Session or raises ReadError."""
