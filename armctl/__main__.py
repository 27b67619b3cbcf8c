from armctl.cli.main import main

main()
