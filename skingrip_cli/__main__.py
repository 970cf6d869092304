from skingrip_cli.cli.app import main

main()
