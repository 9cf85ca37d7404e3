from hsr_curate.cli import main

main()
