"""``python -m ahfd``: the ``ahfd`` command line (it belongs to the top layer, ``cli``)."""

if __name__ == "__main__":
    import cli

    cli.main()
