from flocknav.cli import main

main()
