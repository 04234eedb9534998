from stableplace.cli import main

main()
