"""The robots' hosts: the pipe protocol, the backend seams, the process pool, the worker loop."""
