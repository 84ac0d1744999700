// The Go client of tether.v1. It builds offline from Debian 12's Go packages:
// ./generate writes the stubs (tetherpb/) and vendor/ (links into
// /usr/share/gocode/src); both are generated, never committed.
module tether.dev/tether/clients/go

go 1.19

require (
	google.golang.org/grpc v1.33.3
	google.golang.org/protobuf v1.28.1
)

require (
	github.com/golang/protobuf v1.5.2 // indirect
	golang.org/x/net v0.7.0 // indirect
	golang.org/x/sys v0.3.0 // indirect
	golang.org/x/text v0.7.0 // indirect
	google.golang.org/genproto v0.0.0-20200413115906-b5235f65be36 // indirect
)
