package tether_test

import (
	"context"
	"errors"
	"fmt"
	"log"
	"os"
	"time"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/tetherpb"
)

// Compiled, not run (no Output): the calls docs/clients.md shows.

func ExampleNew() {
	ctx := context.Background()
	c, err := tether.New("127.0.0.1:50051", tether.WithTimeout(5*time.Second))
	if err != nil {
		log.Fatal(err)
	}
	defer c.Close()
	st, err := c.SystemStatus(ctx)
	if err != nil {
		log.Fatal(err)
	}
	fmt.Println(st.Source)

	if _, err := c.CreateOperator(ctx, "alice", "Alice Rossi"); errors.Is(err, tether.ErrAlreadyExists) {
		fmt.Println("alice is already enrolled")
	}
	_, err = c.GetOperator(ctx, tether.OperatorName("nobody"))
	var e *tether.Error
	if errors.Is(err, tether.ErrNotFound) && errors.As(err, &e) {
		fmt.Println(tether.CodeName(e.Code), e.Message, e.Method)
	}
	// A longer deadline for one call.
	slow, cancel := context.WithTimeout(ctx, time.Minute)
	defer cancel()
	photo, _ := os.ReadFile("alice.jpg")
	if _, err := c.UploadEnrollmentImages(slow, "operators/alice", [][]byte{photo}); err != nil {
		log.Print(err)
	}
}

func ExampleWithTLSFiles() {
	c, err := tether.New("robot:50051",
		tether.WithTLSFiles("ca.pem", "agv.pem", "agv.key"),
		tether.WithBearerToken(os.Getenv("TETHER_TOKEN")))
	if err != nil {
		log.Fatal(err)
	}
	defer c.Close()
}

func ExampleClient_WatchTargetPose() {
	c, _ := tether.New("127.0.0.1:50051")
	defer c.Close()
	ctx, stop := context.WithTimeout(context.Background(), 10*time.Second)
	defer stop()
	err := c.WatchTargetPose(ctx, tether.StreamOptions{MaxRateHz: 10,
		OnReconnect: func(e tether.ReconnectEvent) { log.Printf("%v; again in %v", e.Err, e.Delay) }},
		func(p *tetherpb.TargetPose) error {
			cov := p.PositionCovarianceM2
			fmt.Println(p.Sequence, p.State, p.PositionM.GetX(), p.PositionM.GetY(), cov.GetXx(), cov.GetXy(), cov.GetYy())
			if p.Sequence > 1000 {
				return tether.Stop
			}
			return nil
		})
	if err != nil && !errors.Is(err, context.DeadlineExceeded) {
		log.Fatal(err)
	}
}

func ExampleClient_TargetPoses() {
	c, _ := tether.New("127.0.0.1:50051")
	defer c.Close()
	sub := c.TargetPoses(context.Background(), tether.StreamOptions{})
	n := 0
	for p := range sub.C {
		fmt.Println(p.Sequence)
		if n++; n == 10 {
			sub.Cancel()
		}
	}
	if err := sub.Err(); err != nil {
		log.Fatal(err)
	}
}
